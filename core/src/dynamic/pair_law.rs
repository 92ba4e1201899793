//! The pair laws of a loaded library (see [`abi::PairLawDecl`]): a whole law for one
//! combination of part names, which the library runs over a run of listed pairs in one C call,
//! as the engine runs a built-in fused kernel.

use super::abi;
use super::export::{kinematics_to_c, output_from_c, properties_to_c};
use crate::contact::batch::{PairBatch, PairResults};
use crate::contact::{ContactKinematics, ContactLaw, ContactOutput, ContactSpec, HistoryKind, NormalModel};
use crate::error::{CoreError, Result};
use crate::material::PairProperties;
use std::ffi::c_void;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub(crate) struct PairLawFns {
    pub(crate) normal: String,
    pub(crate) damping: String,
    pub(crate) tangential: String,
    pub(crate) rolling: Option<String>,
    pub(crate) description: String,
    pub(crate) path: PathBuf,
    pub(crate) history: Vec<HistoryKind>,
    pub(crate) create: abi::CreateFn,
    pub(crate) destroy: abi::DestroyFn,
    pub(crate) evaluate_run: abi::PairRunFn,
    pub(crate) evaluate_contact: abi::ContactFn,
    pub(crate) elastic_energy: abi::EnergyFn,
    pub(crate) last_error: abi::LastErrorFn,
}

/// A pair law a library declared, as the registry keeps it: chosen by
/// [`crate::registry::Registry::build_law`] for a contact spec that names exactly its parts.
#[derive(Clone)]
pub struct LibraryPairLaw {
    pub(crate) inner: Arc<PairLawFns>,
}

impl std::fmt::Debug for LibraryPairLaw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LibraryPairLaw").field("parts", &self.label()).field("path", &self.inner.path).finish()
    }
}

impl crate::registry::ExternalPairLaw for LibraryPairLaw {
    fn label(&self) -> String {
        LibraryPairLaw::label(self)
    }
    fn description(&self) -> &str {
        LibraryPairLaw::description(self)
    }
    fn origin(&self) -> &Path {
        self.path()
    }
    fn matches(&self, spec: &ContactSpec) -> bool {
        LibraryPairLaw::matches(self, spec)
    }
    fn instantiate(&self, spec: &ContactSpec, values: &[f64], normal: Arc<dyn NormalModel>) -> Result<Arc<dyn ContactLaw>> {
        Ok(Arc::new(LibraryPairLaw::instantiate(self, spec, values, normal)?))
    }
}

impl LibraryPairLaw {
    /// `normal+damping+tangential[+rolling]`, as [`ContactSpec::label`] writes it.
    pub fn label(&self) -> String {
        let i = &self.inner;
        let mut s = format!("{}+{}+{}", i.normal, i.damping, i.tangential);
        if let Some(r) = &i.rolling {
            s.push('+');
            s.push_str(r);
        }
        s
    }
    pub fn description(&self) -> &str {
        &self.inner.description
    }
    pub fn path(&self) -> &Path {
        &self.inner.path
    }
    /// The part names, in the order normal, damping, tangential, rolling.
    pub fn parts(&self) -> [Option<&str>; 4] {
        let i = &self.inner;
        [Some(i.normal.as_str()), Some(i.damping.as_str()), Some(i.tangential.as_str()), i.rolling.as_deref()]
    }
    /// Whether `spec` names exactly these parts.
    pub fn matches(&self, spec: &ContactSpec) -> bool {
        let i = &self.inner;
        spec.normal.name == i.normal
            && spec.damping.name == i.damping
            && spec.tangential.name == i.tangential
            && spec.rolling.as_ref().map(|r| &r.name) == i.rolling.as_ref()
    }

    fn last_error(&self) -> String {
        let mut buf = vec![0u8; 1024];
        let n = unsafe { (self.inner.last_error)(buf.as_mut_ptr(), buf.len()) };
        buf.truncate(n.min(1024));
        String::from_utf8_lossy(&buf).into_owned()
    }

    fn status(&self, code: i32, what: &str) -> Result<()> {
        match code {
            abi::STATUS_OK => Ok(()),
            abi::STATUS_PANIC => Err(CoreError::Plugin {
                path: self.inner.path.clone(),
                reason: format!("pair law `{}` panicked in {what} (caught inside the library): {}", self.label(), self.last_error()),
            }),
            c => Err(CoreError::Plugin {
                path: self.inner.path.clone(),
                reason: format!("pair law `{}` failed in {what} with status {c}: {}", self.label(), self.last_error()),
            }),
        }
    }

    /// An instance for `spec` with the parameter values of its parts (in the order of
    /// [`abi::PairLawDecl`]); `normal` is the spec's normal part, which gives the gap the law
    /// reaches as it does for the parts composed.
    pub fn instantiate(&self, spec: &ContactSpec, values: &[f64], normal: Arc<dyn NormalModel>) -> Result<LoadedPairLaw> {
        let mut instance: *mut c_void = std::ptr::null_mut();
        let code = unsafe { (self.inner.create)(values.as_ptr(), values.len(), &mut instance) };
        self.status(code, "create")?;
        if instance.is_null() {
            return Err(CoreError::Plugin {
                path: self.inner.path.clone(),
                reason: format!("pair law `{}`: `create` gave a null instance; fix the plugin", self.label()),
            });
        }
        let mut offset = 0;
        let mut tangent_vectors = Vec::new();
        for k in &self.inner.history {
            if *k == HistoryKind::TangentVector {
                tangent_vectors.push(offset);
            }
            offset += k.len();
        }
        Ok(LoadedPairLaw { spec: spec.clone(), law: self.clone(), instance, normal, tangent_vectors, history_len: offset })
    }
}

/// A library's pair law with its parameter values: a [`ContactLaw`] like a built-in fused
/// kernel. Each run of pairs is one C call ([`abi::PairRun`] over the engine's own arrays).
pub struct LoadedPairLaw {
    spec: ContactSpec,
    law: LibraryPairLaw,
    instance: *mut c_void,
    normal: Arc<dyn NormalModel>,
    tangent_vectors: Vec<usize>,
    history_len: usize,
}

// SAFETY: the interface's rule: a law's functions are thread-safe, and an instance is shared
// between threads until `destroy`.
unsafe impl Send for LoadedPairLaw {}
unsafe impl Sync for LoadedPairLaw {}

impl Drop for LoadedPairLaw {
    fn drop(&mut self) {
        unsafe { (self.law.inner.destroy)(self.instance) }
    }
}

impl LoadedPairLaw {
    /// The engine has no error path inside a step: a failing call stops it with the library's
    /// message.
    fn check(&self, code: i32, what: &str) {
        if let Err(e) = self.law.status(code, what) {
            panic!("{e}");
        }
    }
}

impl ContactLaw for LoadedPairLaw {
    fn spec(&self) -> &ContactSpec {
        &self.spec
    }
    fn history_len(&self) -> usize {
        self.history_len
    }
    fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64 {
        self.normal.max_gap(pair, r_star).max(0.0)
    }
    fn is_fused(&self) -> bool {
        true
    }
    fn evaluate(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput> {
        let (k, p) = (kinematics_to_c(kin), properties_to_c(pair));
        let mut out = abi::ContactOutput::default();
        let mut in_contact = 0u32;
        let code = unsafe { (self.law.inner.evaluate_contact)(self.instance, &k, &p, history.as_mut_ptr(), history.len(), &mut out, &mut in_contact) };
        self.check(code, "evaluate_contact");
        (in_contact != 0).then(|| output_from_c(&out))
    }
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64 {
        let (k, p) = (kinematics_to_c(kin), properties_to_c(pair));
        let mut energy = 0.0;
        let code = unsafe { (self.law.inner.elastic_energy)(self.instance, &k, &p, history.as_ptr(), history.len(), &mut energy) };
        self.check(code, "elastic_energy");
        energy
    }
    fn flip_history(&self, history: &mut [f64]) {
        crate::contact::flip_tangent_vectors(&self.tangent_vectors, history)
    }
    /// One C call for the run, over the engine's arrays as they are.
    fn evaluate_pairs(&self, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        let n = batch.pairs.len();
        assert!(results.history.len() == n * results.stride && results.active.len() == n, "a history record and a flag per pair");
        assert!(batch.points.len() == batch.bodies.len(), "a point and a body per particle");
        let (force, torque) = match results.sums.as_mut() {
            Some(sums) => {
                let (f, t, len) = sums.raw_parts();
                assert_eq!(len, batch.points.len(), "a sum per particle");
                (f as *mut [f64; 3], t as *mut [f64; 3])
            }
            None => (std::ptr::null_mut(), std::ptr::null_mut()),
        };
        let axes = batch.images.periodic_axes();
        let run = abi::PairRun {
            points: batch.points.as_ptr() as *const abi::PairPoint,
            bodies: batch.bodies.as_ptr() as *const abi::PairBody,
            n_particles: batch.points.len(),
            pairs: batch.pairs.as_ptr(),
            n_pairs: n,
            periodic: axes.map(|a| a.is_some() as u32),
            reserved: 0,
            box_length: axes.map(|a| a.map_or(0.0, |(_, l)| l)),
            gap_bound: batch.gap_bound,
            properties: properties_to_c(batch.properties),
            dt: batch.dt,
            history: results.history.as_mut_ptr(),
            stride: results.stride,
            active: results.active.as_mut_ptr() as *mut u8,
            inactive_history_is_zero: results.inactive_history_is_zero as u32,
            reserved2: 0,
            force,
            torque,
            outputs: results.outputs.as_mut().map_or(std::ptr::null_mut(), |o| {
                assert_eq!(o.len(), n, "an output per pair");
                o.as_mut_ptr() as *mut abi::ContactOutput
            }),
        };
        let code = unsafe { (self.law.inner.evaluate_run)(self.instance, &run) };
        self.check(code, "evaluate_run");
    }
}
