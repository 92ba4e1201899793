//! The cube root of the JKR lanes: `f64::cbrt`'s bits, lane by lane, without a call per lane.

#![allow(clippy::needless_range_loop)]

use super::{Lanes, LANES};

/// Cube roots of `x`, lane by lane: the fast path of the correctly rounded cube root that
/// `f64::cbrt` is here (CORE-MATH's, as Rust's libm ports it, round to nearest) in branch-free
/// form, and `f64::cbrt` itself for the lanes that leave it (zero, subnormal, infinite or NaN
/// input, and the rare results near a rounding boundary). The same bits as `f64::cbrt` (tested).
#[inline(always)]
pub(crate) fn cube_roots(x: &Lanes) -> Lanes {
    let (mut root, slow) = cube_roots_fast(x);
    for l in 0..LANES {
        if slow[l] {
            root[l] = x[l].cbrt();
        }
    }
    root
}

/// The fast path of [`cube_roots`] and the lanes it does not decide.
#[inline(always)]
pub(super) fn cube_roots_fast(x: &Lanes) -> (Lanes, [bool; LANES]) {
    const SIG_MASK: u64 = (1 << 52) - 1;
    const ESCALE_1: u64 = 0x3ff428a2f98d728b; // 2^(1/3)
    const ESCALE_2: u64 = 0x3ff965fea53d6e3d; // 2^(2/3)
    let c = [f64::from_bits(0x3fe1b0babccfef9c), f64::from_bits(0x3fe2c9a3e94d1da5), f64::from_bits(0xbfc4dc30b1a1ddba), f64::from_bits(0x3f97a8d3e4ec9b07)];
    let (u0, u1) = (f64::from_bits(0x3fd5555555555555), f64::from_bits(0x3fcc71c71c71c71c));
    let (tiny_75, ulp_52, half_ulp) = (f64::from_bits((1023 - 75) << 52), f64::from_bits((1023 - 52) << 52), f64::from_bits((1023 - 53) << 52));
    let mut root = Lanes::ZERO;
    let mut slow = [false; LANES];
    for l in 0..LANES {
        let hx = x[l].to_bits();
        let mant = hx & SIG_MASK;
        let sign = hx >> 63;
        let e0 = (hx >> 52) as u32 & 0x7ff;
        let special = ((e0 + 1) & 0x7ff) < 2;
        let e = e0.wrapping_add(3072);
        let cvt1 = mant | (0x3ff << 52);
        let (et, it) = (e / 3, e % 3);
        let zz = f64::from_bits((cvt1 + ((it as u64) << 52)) | (sign << 63));
        let escale = if it == 0 {
            1.0f64.to_bits()
        } else if it == 1 {
            ESCALE_1
        } else {
            ESCALE_2
        };
        let isc = f64::from_bits(escale | (sign << 63));
        let z = f64::from_bits(cvt1);
        let r = 1.0 / z;
        let scale = if it == 0 {
            1.0
        } else if it == 1 {
            0.5
        } else {
            0.25
        };
        let rr = r * if sign == 1 { -scale } else { scale };
        let z2 = z * z;
        let c0 = c[0] + z * c[1];
        let c2 = c[2] + z * c[3];
        let mut y = c0 + z2 * c2;
        let y2 = y * y;
        let h = y2 * (y * r) - 1.0;
        y -= (h * y) * (u0 - u1 * h);
        y *= isc;
        let y2 = y * y;
        let y2l = y.mul_add(y, -y2);
        let y3 = y2 * y;
        let y3l = y.mul_add(y2, -y3) + y * y2l;
        let h = ((y3 - zz) + y3l) * rr;
        let mut dy = h * (y * u0);
        let y1 = y - dy;
        dy = (y - y1) - dy;
        let ady = dy.abs();
        let near_half = (ady - half_ulp).abs() < tiny_75 || (ady - (ulp_52 + half_ulp)).abs() < tiny_75;
        let cvt3 = y1.to_bits().wrapping_add((et.wrapping_sub(342).wrapping_sub(1023) as u64) << 52);
        let m0 = cvt3 << 30;
        let near_boundary = (m0 ^ (m0 >> 63)) <= (1u64 << 30);
        root[l] = f64::from_bits(cvt3);
        slow[l] = special | near_half | near_boundary;
    }
    (root, slow)
}
