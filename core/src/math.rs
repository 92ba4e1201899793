//! Math aliases. Everything inside the engine is SI and `f64`.

pub type Vec3 = nalgebra::Vector3<f64>;
pub type Mat3 = nalgebra::Matrix3<f64>;
pub type Quat = nalgebra::UnitQuaternion<f64>;

/// `v` with its component along the unit vector `n` removed.
#[inline]
pub fn tangential_part(v: &Vec3, n: &Vec3) -> Vec3 {
    v - n * v.dot(n)
}
