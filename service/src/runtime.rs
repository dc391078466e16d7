//! The only module that touches tract: load each region's ONNX network once, run it.
//!
//! # Plans
//! Each network is loaded with its frame axis declared as `padding_multiple · k` (a symbol `k`),
//! which lets tract unify the U-Net's skip concatenations, then decluttered once. Running a
//! symbolic plan re-derives shapes and picks kernels on every call, so for each padded length a
//! *concretised* plan (`k` bound, then optimised) is built on first use and cached (the most
//! recently used `MAX_PLANS` per region). Plans are immutable and shared across threads
//! (`Arc`); every call spawns its own cheap state, so `RegionModel` is `Send + Sync` and can run
//! inside `spawn_blocking` from any thread.
//!
//! # Rewrites and the patched tract
//! At load, `runtime::rewrite` replaces two patterns tract-core runs slowly on these networks:
//! the ELU activation becomes `max(x, exp(min(x, 0)) − 1)`, its negative branch one pass of
//! ours, and the depthwise upsampling one op of ours; both compute tract's own values bit for
//! bit. tract-core itself is patched (`service/vendor/README.md`): its lazy im2col copies
//! stride-1 panels as blocks and its 1-D max pool walks rows, again with unchanged results.
//!
//! # Padding
//! `run` takes any length `T ≥ 1`, pads to the next multiple by repeating the last frame (the
//! bundle contract) and crops the output back to `T`.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};

use ndarray::{Array2, Array3, ArrayView2, Axis};
use tract_onnx::prelude::*;

use crate::bundle::Bundle;

mod rewrite;

/// Most concretised plans kept per region (each holds its own packed weights, about 3 MB for the
/// width-16 networks); past it the least recently used one makes room, so requests of ever-new
/// lengths cost plan builds, not memory.
const MAX_PLANS: usize = 48;
/// The nice value of a background plan build (20–40 ms of CPU alone, 60–90 ms of wall time beside
/// a session's edits): it yields the core to the requests running meanwhile on the symbolic plan
/// instead of stretching them (a fresh server's first drag), yet keeps about a tenth of a
/// saturated core, so that under full load the plans still arrive within a second or so (at 19
/// they starved in a saturated one-core bench, and the symbolic plan, twice to several times
/// slower, went on serving).
const BUILDER_NICE: i32 = 10;
/// Most plans a region builds in the background at once because a run needed them: a burst of
/// new lengths must not start a thread each. A build ahead of need ([`Build::Ahead`]) starts only
/// when none is running, and does not count here.
const MAX_BUILDS: usize = 2;

/// Why a network could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// tract refused to load or optimise a network.
    #[error("cannot load {region}: {message}")]
    Load { region: String, message: String },
    /// tract failed while running a network.
    #[error("inference failed in {region}: {message}")]
    Run { region: String, message: String },
    /// The caller passed a tensor of the wrong shape (a bug upstream, not a client error).
    #[error("{region}: input has {got} channels, the network takes {expected}")]
    Shape { region: String, got: usize, expected: usize },
}

type Plan = Arc<TypedRunnableModel>;

/// A function standing in for a network (synthetic bundles in tests).
pub type RegionFn = Arc<dyn Fn(ArrayView2<f32>) -> Array2<f32> + Send + Sync>;

/// The networks of every region of a bundle.
#[derive(Debug)]
pub struct Models {
    regions: Vec<RegionModel>,
}

/// One region's fused regressor + autoencoder.
pub struct RegionModel {
    name: String,
    n_in: usize,
    n_out: usize,
    multiple: usize,
    backend: Backend,
}

enum Backend {
    Tract(Box<TractNet>),
    Function(RegionFn),
}

/// A decluttered network plus its cache of per-length optimised plans.
struct TractNet {
    decluttered: Arc<TypedModel>,
    k: Symbol,
    multiple: usize,
    symbolic: Plan,
    plans: Arc<PlanCache>,
    /// Lengths whose plan a background thread is building, and why.
    building: Arc<Mutex<HashMap<usize, Build>>>,
}

/// Why a plan is being built in the background.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Build {
    /// A run met this length and went to the symbolic plan.
    Needed,
    /// A run met the length one padding multiple away: a drag's window grows or shrinks by a
    /// multiple every few edits, and without this each step to a new length ran on the symbolic
    /// plan (30 of a fresh server's first 300 drag edits; BENCHMARKS.md, seventh session).
    Ahead,
}

impl std::fmt::Debug for RegionModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self.backend {
            Backend::Tract(_) => "tract",
            Backend::Function(_) => "function",
        };
        f.debug_struct("RegionModel")
            .field("name", &self.name)
            .field("n_in", &self.n_in)
            .field("n_out", &self.n_out)
            .field("backend", &kind)
            .finish()
    }
}

impl Models {
    /// Loads every region network of `bundle` from `dir` (the bundle has been verified).
    pub fn load(dir: &Path, bundle: &Bundle) -> Result<Models, RuntimeError> {
        let regions = bundle
            .regions
            .iter()
            .map(|r| {
                let net = TractNet::load(&dir.join(&r.file), &r.name, r.inputs.len(), bundle.padding_multiple)?;
                tracing::info!(region = %r.name, n_in = r.inputs.len(), n_out = r.outputs.len(), "network loaded");
                Ok(RegionModel {
                    name: r.name.clone(),
                    n_in: r.inputs.len(),
                    n_out: r.outputs.len(),
                    multiple: bundle.padding_multiple,
                    backend: Backend::Tract(Box::new(net)),
                })
            })
            .collect::<Result<_, RuntimeError>>()?;
        Ok(Models { regions })
    }

    /// Models from plain functions, one per region of `bundle` in order (tests, no tract).
    pub fn from_functions(bundle: &Bundle, fns: Vec<RegionFn>) -> Models {
        let regions = bundle
            .regions
            .iter()
            .zip(fns)
            .map(|(r, f)| RegionModel {
                name: r.name.clone(),
                n_in: r.inputs.len(),
                n_out: r.outputs.len(),
                multiple: bundle.padding_multiple,
                backend: Backend::Function(f),
            })
            .collect();
        Models { regions }
    }

    /// The region called `name`.
    pub fn region(&self, name: &str) -> Option<&RegionModel> {
        self.regions.iter().find(|r| r.name == name)
    }

    /// All regions, bundle order.
    pub fn regions(&self) -> &[RegionModel] {
        &self.regions
    }
}

impl RegionModel {
    /// Region name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Input channels.
    pub fn n_in(&self) -> usize {
        self.n_in
    }

    /// Output channels.
    pub fn n_out(&self) -> usize {
        self.n_out
    }

    /// Runs the network on `(n_in, T)` raw inputs, returns `(n_out, T)` weights.
    pub fn run(&self, input: ArrayView2<f32>) -> Result<Array2<f32>, RuntimeError> {
        if input.nrows() != self.n_in {
            return Err(RuntimeError::Shape { region: self.name.clone(), got: input.nrows(), expected: self.n_in });
        }
        let t = input.ncols();
        if t == 0 {
            return Ok(Array2::zeros((self.n_out, 0)));
        }
        let padded = pad_edge(input, t.div_ceil(self.multiple) * self.multiple);
        // A panic inside the network (a tract bug on some shape) becomes this call's error, so
        // that a session survives it (see `pipeline::session`, which then recomputes everything).
        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match &self.backend {
            Backend::Tract(net) => net.run(padded, &self.name),
            Backend::Function(f) => Ok(f(padded.view())),
        }));
        let out = ran.map_err(|panic| RuntimeError::Run { region: self.name.clone(), message: format!("the network panicked: {}", panic_message(&*panic)) })??;
        let out = out.slice(ndarray::s![.., ..t]).to_owned();
        // A network that blows up must fail the call: NaN would reach clients as JSON null.
        if let Some(bad) = out.iter().find(|v| !v.is_finite()) {
            return Err(RuntimeError::Run { region: self.name.clone(), message: format!("the network produced a non-finite weight ({bad})") });
        }
        Ok(out)
    }

    /// Runs on the symbolic plan, never a concretised one (benchmarks: what concretising buys).
    #[doc(hidden)]
    pub fn run_symbolic(&self, input: ArrayView2<f32>) -> Result<Array2<f32>, RuntimeError> {
        match &self.backend {
            Backend::Tract(net) => {
                let t = input.ncols();
                let padded = pad_edge(input, t.div_ceil(self.multiple) * self.multiple);
                let out = net.run_plan(&net.symbolic, padded, &self.name)?;
                Ok(out.slice(ndarray::s![.., ..t]).to_owned())
            }
            Backend::Function(_) => self.run(input),
        }
    }

    /// Runs once on the concretised plan for `input`'s padded length, timing every node: per
    /// op kind, (name, nodes, total time) (benchmarks: where tract spends a run).
    #[doc(hidden)]
    pub fn profile(&self, input: ArrayView2<f32>) -> Result<Vec<(String, usize, std::time::Duration)>, RuntimeError> {
        let Backend::Tract(net) = &self.backend else { return Ok(Vec::new()) };
        let padded = pad_edge(input, input.ncols().div_ceil(self.multiple) * self.multiple);
        let plan = net.plan(padded.ncols(), &self.name)?;
        let err = |e: TractError| RuntimeError::Run { region: self.name.clone(), message: format!("{e:#}") };
        let mut state = TypedSimpleState::new(&plan).map_err(err)?;
        let mut by_op: HashMap<String, (usize, std::time::Duration)> = HashMap::new();
        let tensor: Tensor = padded.insert_axis(Axis(0)).into();
        state
            .run_plan_with_eval(tvec!(tensor.into()), |session, op_state, node, inputs| {
                let started = std::time::Instant::now();
                let out = tract_onnx::tract_core::plan::eval(session, op_state, node, inputs);
                let entry = by_op.entry(node.op().name().to_string()).or_default();
                entry.0 += 1;
                entry.1 += started.elapsed();
                out
            })
            .map_err(err)?;
        Ok(by_op.into_iter().map(|(k, (n, d))| (k, n, d)).collect())
    }

    /// Concrete plans cached and being built in the background now (benchmarks: time the
    /// steady state, not the builds).
    #[doc(hidden)]
    pub fn plans_cached_and_building(&self) -> (usize, usize) {
        match &self.backend {
            Backend::Tract(net) => (net.plans.len(), net.building.lock().map_or(0, |b| b.len())),
            Backend::Function(_) => (0, 0),
        }
    }

    /// Builds the plans for these lengths now, so that first requests do not pay for it.
    pub fn warm(&self, lengths: &[usize]) -> Result<(), RuntimeError> {
        if let Backend::Tract(net) = &self.backend {
            for &t in lengths {
                net.plan(t.max(1).div_ceil(self.multiple) * self.multiple, &self.name)?;
            }
        }
        Ok(())
    }
}

/// The network at `path`, decluttered, its frame axis `padding_multiple · k` (the symbol returned).
fn import(path: &Path, n_in: usize, multiple: usize) -> TractResult<(TypedModel, Symbol)> {
    let mut model = tract_onnx::onnx().model_for_path(path)?;
    let k = model.symbols.sym("k");
    let frames = TDim::from(k.clone()) * multiple as i64;
    model.set_input_fact(0, f32::fact([1.to_dim(), n_in.to_dim(), frames]).into())?;
    Ok((model.into_typed()?.into_decluttered()?, k))
}

/// Binds the frame axis to `t` frames and optimises: a plan tract runs faster than the symbolic one.
fn build_plan(model: &TypedModel, k: &Symbol, multiple: usize, t: usize, region: &str) -> Result<Plan, RuntimeError> {
    let err = |e: TractError| RuntimeError::Load { region: region.to_owned(), message: format!("{e:#}") };
    let started = std::time::Instant::now();
    let subs = HashMap::from([(k.clone(), TDim::Val((t / multiple) as i64))]);
    let plan = model.set_symbols(&subs).and_then(optimise).map_err(err)?;
    tracing::debug!(region, frames = t, ms = started.elapsed().as_secs_f64() * 1e3, "plan built");
    Ok(plan)
}

/// Optimises a decluttered model into a plan. Every k=3 convolution packs its input straight
/// into the matrix product (tract's lazy im2col) rather than materialising an im2col copy first,
/// which tract does by default below a kernel of 6: the copy was a fifth of these networks' run
/// time, and lazy packing measured 5–10% faster at 64–202 frames, the same at 512–1024
/// (BENCHMARKS.md, fourth session).
fn optimise(model: TypedModel) -> TractResult<Plan> {
    let scope = tract_onnx::tract_core::knobs::KnobScope::new([("TRACT_LAZY_IM2COL_MIN_KERNEL", "3")])?;
    scope.enter(|| model.into_optimized()?.into_runnable())
}

/// Concretised plans by padded length, least recently used out first.
struct PlanCache {
    plans: RwLock<HashMap<usize, CachedPlan>>,
    /// Ticks on every hit, so that each plan knows when it last served.
    clock: AtomicU64,
    /// Most plans kept.
    capacity: usize,
}

struct CachedPlan {
    plan: Plan,
    last_used: AtomicU64,
}

impl PlanCache {
    fn with_capacity(capacity: usize) -> PlanCache {
        PlanCache { plans: RwLock::default(), clock: AtomicU64::new(0), capacity }
    }

    fn len(&self) -> usize {
        self.plans.read().map_or(0, |m| m.len())
    }

    fn is_full(&self) -> bool {
        self.len() >= self.capacity
    }

    /// Whether a plan for `t` frames is kept (without marking it used).
    fn contains(&self, t: usize) -> bool {
        self.plans.read().is_ok_and(|m| m.contains_key(&t))
    }

    /// The plan for `t` frames, marked as just used.
    fn get(&self, t: usize) -> Option<Plan> {
        let map = self.plans.read().ok()?;
        let hit = map.get(&t)?;
        hit.last_used.store(self.clock.fetch_add(1, Ordering::Relaxed) + 1, Ordering::Relaxed);
        Some(hit.plan.clone())
    }

    /// Keeps `plan` for `t` frames, dropping the least recently used plan when full. A plan
    /// dropped while a run holds it lives on until that run ends (`Arc`).
    fn keep(&self, t: usize, plan: &Plan) {
        let Ok(mut map) = self.plans.write() else { return };
        if map.len() >= self.capacity && !map.contains_key(&t) {
            if let Some(oldest) = map.iter().min_by_key(|(_, c)| c.last_used.load(Ordering::Relaxed)).map(|(t, _)| *t) {
                map.remove(&oldest);
            }
        }
        let now = self.clock.fetch_add(1, Ordering::Relaxed) + 1;
        map.insert(t, CachedPlan { plan: plan.clone(), last_used: AtomicU64::new(now) });
    }
}

/// Lowers the calling thread's scheduling priority to [`BUILDER_NICE`] (on Linux a thread's own
/// nice value). Best effort.
fn lower_thread_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: setpriority only reads its integer arguments; on Linux, `who = 0` with
        // PRIO_PROCESS names the calling thread.
        let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, BUILDER_NICE) };
        if rc != 0 {
            tracing::debug!(cause = %std::io::Error::last_os_error(), "cannot lower the plan builder's priority");
        }
    }
}

/// The text of a caught panic, when it has one.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> &str {
    panic.downcast_ref::<&str>().copied().or_else(|| panic.downcast_ref::<String>().map(String::as_str)).unwrap_or("no message")
}

impl TractNet {
    fn load(path: &Path, region: &str, n_in: usize, multiple: usize) -> Result<TractNet, RuntimeError> {
        let err = |e: TractError| RuntimeError::Load { region: region.to_owned(), message: format!("{e:#}") };
        let (mut decluttered, k) = import(path, n_in, multiple).map_err(err)?;
        let elu = rewrite::elu(&mut decluttered).map_err(err)?;
        let upsamplings = rewrite::upsampling(&mut decluttered).map_err(err)?;
        let decluttered = decluttered.into_decluttered().map_err(err)?;
        tracing::debug!(region, elu, upsamplings, "activations and upsamplings rewritten");
        let symbolic = optimise(decluttered.clone()).map_err(err)?;
        Ok(TractNet {
            decluttered: Arc::new(decluttered),
            k,
            multiple,
            symbolic,
            plans: Arc::new(PlanCache::with_capacity(MAX_PLANS)),
            building: Arc::default(),
        })
    }

    /// The optimised plan for exactly `t` frames (a multiple of the padding multiple), built now
    /// if it is not cached yet (`warm`).
    fn plan(&self, t: usize, region: &str) -> Result<Plan, RuntimeError> {
        if let Some(p) = self.cached(t) {
            return Ok(p);
        }
        let plan = build_plan(&self.decluttered, &self.k, self.multiple, t, region)?;
        self.plans.keep(t, &plan);
        Ok(plan)
    }

    fn cached(&self, t: usize) -> Option<Plan> {
        self.plans.get(t)
    }

    /// Runs on the plan for this length when it is cached. Otherwise on the symbolic plan, while
    /// a background thread builds the concrete one: building takes 20–40 ms, which would
    /// otherwise land on the request (a drag meets a new window length every few edits).
    fn run(&self, padded: Array2<f32>, region: &str) -> Result<Array2<f32>, RuntimeError> {
        let t = padded.ncols();
        let plan = self.cached(t).unwrap_or_else(|| {
            self.build_in_background(t, Build::Needed, region);
            tracing::debug!(region, frames = t, "no plan for this length yet: the symbolic plan serves");
            self.symbolic.clone()
        });
        self.build_neighbours_ahead(t, region);
        self.run_plan(&plan, padded, region)
    }

    /// Starts building the plan one padding multiple longer or shorter than `t` when it is
    /// missing and the cache has room: a guess never evicts a plan that served.
    fn build_neighbours_ahead(&self, t: usize, region: &str) {
        if self.plans.is_full() {
            return;
        }
        let neighbours = [t + self.multiple, t.saturating_sub(self.multiple)];
        if let Some(&n) = neighbours.iter().find(|&&n| n > 0 && !self.plans.contains(n)) {
            self.build_in_background(n, Build::Ahead, region);
        }
    }

    /// Starts building the plan for `t` frames unless it is being built already, or, for a
    /// needed one, [`MAX_BUILDS`] needed ones are; one ahead of need waits until none is.
    fn build_in_background(&self, t: usize, why: Build, region: &str) {
        let started = self.building.lock().is_ok_and(|mut b| {
            let room = match why {
                Build::Needed => b.values().filter(|&&w| w == Build::Needed).count() < MAX_BUILDS,
                Build::Ahead => b.is_empty(),
            };
            if !room || b.contains_key(&t) {
                return false;
            }
            b.insert(t, why);
            true
        });
        if !started {
            return;
        }
        let (model, k, multiple) = (self.decluttered.clone(), self.k.clone(), self.multiple);
        let (plans, building, region) = (self.plans.clone(), self.building.clone(), region.to_owned());
        let spawned = std::thread::Builder::new().name("facedit-plan".into()).spawn(move || {
            lower_thread_priority();
            match build_plan(&model, &k, multiple, t, &region) {
                // The cache may have filled since the guess was made.
                Ok(_) if why == Build::Ahead && plans.is_full() => (),
                Ok(plan) => plans.keep(t, &plan),
                Err(err) => tracing::warn!(region, frames = t, cause = %err, "cannot build a plan; the symbolic one serves"),
            }
            if let Ok(mut b) = building.lock() {
                b.remove(&t);
            }
        });
        if let Err(err) = spawned {
            tracing::warn!(cause = %err, "cannot start a plan builder");
            if let Ok(mut b) = self.building.lock() {
                b.remove(&t);
            }
        }
    }

    fn run_plan(&self, plan: &Plan, padded: Array2<f32>, region: &str) -> Result<Array2<f32>, RuntimeError> {
        let err = |e: TractError| RuntimeError::Run { region: region.to_owned(), message: format!("{e:#}") };
        let tensor: Tensor = padded.insert_axis(Axis(0)).into();
        let out = plan.run(tvec!(tensor.into())).map_err(err)?;
        let view = out[0].to_plain_array_view::<f32>().map_err(err)?;
        let out3: Array3<f32> = view.to_owned().into_dimensionality().map_err(|e| err(e.into()))?;
        Ok(out3.index_axis_move(Axis(0), 0))
    }
}

/// `(C, T)` -> `(C, len)`, repeating the last frame.
fn pad_edge(x: ArrayView2<f32>, len: usize) -> Array2<f32> {
    let t = x.ncols();
    let mut out = Array2::zeros((x.nrows(), len));
    out.slice_mut(ndarray::s![.., ..t]).assign(&x);
    for j in t..len {
        out.column_mut(j).assign(&x.column(t - 1));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::testutil::default_bundle_dir;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn models_are_send_and_sync() {
        assert_send_sync::<Models>();
        assert_send_sync::<RegionModel>();
    }

    /// Waits (20 s at most, else fails with `why`) until the plan for `t` frames is cached and no
    /// builder is running: a builder caches its plan before it forgets its length.
    fn await_built(net: &TractNet, t: usize, why: &str) {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while net.cached(t).is_none() || !net.building.lock().unwrap().is_empty() {
            assert!(std::time::Instant::now() < deadline, "{why}");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_plan_builder_runs_at_a_lower_priority_and_leaves_its_caller_alone() {
        let caller = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
        let builder = std::thread::spawn(|| {
            lower_thread_priority();
            unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
        });
        assert_eq!(builder.join().unwrap(), BUILDER_NICE);
        assert_eq!(unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }, caller);
    }

    #[test]
    fn pad_edge_repeats_the_last_frame() {
        let x = ndarray::array![[1.0, 2.0], [3.0, 4.0]];
        assert_eq!(pad_edge(x.view(), 4), ndarray::array![[1.0, 2.0, 2.0, 2.0], [3.0, 4.0, 4.0, 4.0]]);
    }

    #[test]
    fn region_outputs_match_python_test_vectors() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        let models = Models::load(&dir, &bundle).unwrap();
        let vectors: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("test_vectors.json")).unwrap()).unwrap();
        let cases = vectors["regions"].as_array().expect("region vectors");
        assert!(!cases.is_empty());
        for case in cases {
            let name = case["region"].as_str().unwrap();
            let input: Vec<Vec<f32>> = serde_json::from_value(case["input"].clone()).unwrap();
            let expected: Vec<Vec<f32>> = serde_json::from_value(case["output"].clone()).unwrap();
            let x = Array2::from_shape_fn((input.len(), input[0].len()), |(c, t)| input[c][t]);
            let y = models.region(name).unwrap().run(x.view()).unwrap();
            let mut worst = 0.0f32;
            for (c, row) in expected.iter().enumerate() {
                for (t, e) in row.iter().enumerate() {
                    worst = worst.max((y[[c, t]] - e).abs());
                }
            }
            assert!(worst <= 1e-4, "{name}: max abs error {worst}");
        }
    }

    #[test]
    fn any_length_runs_and_plans_are_reused() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        let models = Models::load(&dir, &bundle).unwrap();
        let r = &models.regions()[0];
        let Backend::Tract(net) = &r.backend else { panic!() };
        let iffs = net.decluttered.nodes().iter().filter(|n| n.op().name() == "Iff").count();
        assert_eq!(iffs, 0, "every ELU is rewritten");
        for t in [1usize, 7, 8, 202] {
            let x = Array2::from_elem((r.n_in(), t), 0.3f32);
            assert_eq!(r.run(x.view()).unwrap().dim(), (r.n_out(), t));
        }
        // The concrete plans (8 and 208 frames) are built in the background.
        await_built(net, 208, "the 208-frame plan was never built, or a builder never finished");
        assert!(net.cached(8).is_some());
    }

    /// A full cache makes room for a new length by dropping the plan that served least
    /// recently, and a run of yet another length still gets its plan built: a server that has
    /// met many lengths must not fall back to the symbolic plan (several times slower) for good.
    #[test]
    fn a_full_plan_cache_drops_the_least_recently_used_plan() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        let spec = &bundle.regions[0];
        let mut net = TractNet::load(&dir.join(&spec.file), &spec.name, spec.inputs.len(), bundle.padding_multiple).unwrap();
        net.plans = Arc::new(PlanCache::with_capacity(2));
        net.plan(8, &spec.name).unwrap();
        net.plan(16, &spec.name).unwrap();
        assert!(net.cached(8).is_some(), "8 is now the most recently used");
        net.plan(24, &spec.name).unwrap();
        assert!(net.cached(16).is_none(), "16 served least recently");
        assert!(net.cached(8).is_some() && net.cached(24).is_some());
        let x = Array2::from_elem((spec.inputs.len(), 32), 0.3f32);
        net.run(pad_edge(x.view(), 32), &spec.name).unwrap();
        await_built(&net, 32, "no plan was built for a new length once the cache was full");
        assert!(net.cached(24).is_some() && net.cached(8).is_none(), "8 was used before 24");
    }

    /// A drag's window changes length by a padding multiple every few edits: a run also builds
    /// the plan one multiple away, ahead of need, but never into a full cache (a guess must not
    /// evict a plan that served) and never beside another build.
    #[test]
    fn a_run_builds_the_next_lengths_plan_ahead_while_the_cache_has_room() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        let spec = &bundle.regions[1];
        let m = bundle.padding_multiple;
        let mut net = TractNet::load(&dir.join(&spec.file), &spec.name, spec.inputs.len(), m).unwrap();
        net.plans = Arc::new(PlanCache::with_capacity(3));
        let run = |net: &TractNet, t: usize| {
            let x = Array2::from_elem((spec.inputs.len(), t), 0.3f32);
            net.run(x, &spec.name).unwrap();
        };
        run(&net, 4 * m);
        await_built(&net, 4 * m, "the needed plan was never built");
        run(&net, 4 * m);
        await_built(&net, 5 * m, "the longer neighbour was not built ahead");
        run(&net, 4 * m);
        await_built(&net, 3 * m, "the shorter neighbour was not built ahead");
        assert!(net.plans.is_full());
        run(&net, 5 * m);
        assert!(net.building.lock().unwrap().is_empty(), "a guess started with the cache full");
        assert!(!net.plans.contains(6 * m) && net.plans.contains(3 * m));
    }

    /// The engine's incremental updates splice sub-window runs into a whole window's output:
    /// away from a sub-window's edges (by the receptive field, or at the window's own edges)
    /// they must agree bit for bit, whatever plan serves the sub-window's length.
    #[test]
    fn sub_window_runs_match_the_whole_window_bit_for_bit() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        let models = Models::load(&dir, &bundle).unwrap();
        let whole = 904;
        for (r, spec) in models.regions().iter().zip(&bundle.regions) {
            let rf = bundle.receptive_field_of(spec);
            let x = Array2::from_shape_fn((r.n_in(), whole), |(c, j)| 0.4 + 0.3 * ((c * 7 + j) as f32 * 0.07).sin());
            r.warm(&[whole, 448]).unwrap();
            let full = r.run(x.view()).unwrap();
            // 448 frames runs a cached plan, 512 and 504 frames the symbolic one (not warmed).
            for (a, b) in [(256, 704), (0, 512), (400, whole)] {
                let sub = r.run(x.slice(ndarray::s![.., a..b])).unwrap();
                let lo = if a == 0 { 0 } else { a + rf };
                let hi = if b == whole { whole } else { b - rf };
                let differ = (lo..hi).flat_map(|j| (0..r.n_out()).map(move |c| (c, j))).filter(|&(c, j)| full[[c, j]].to_bits() != sub[[c, j - a]].to_bits()).count();
                assert_eq!(differ, 0, "{}: frames {a}..{b} differ from the whole run in {differ} cells", r.name());
            }
        }
    }

    #[test]
    fn the_upsampling_rewrite_changes_no_bit_of_any_region() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        for r in &bundle.regions {
            let (mut plain, k) = import(&dir.join(&r.file), r.inputs.len(), bundle.padding_multiple).unwrap();
            rewrite::elu(&mut plain).unwrap();
            let mut rewritten = plain.clone();
            assert!(rewrite::upsampling(&mut rewritten).unwrap() > 0, "{}: no upsampling found", r.name);
            for t in [64, 304] {
                let x = Array2::from_shape_fn((r.inputs.len(), t), |(c, j)| 0.5 + 0.4 * ((c * 7 + j) as f32 * 0.031).sin());
                let run = |model: &TypedModel| {
                    let plan = build_plan(&model.clone().into_decluttered().unwrap(), &k, bundle.padding_multiple, t, &r.name).unwrap();
                    let out = plan.run(tvec!(Tensor::from(x.clone().insert_axis(Axis(0))).into())).unwrap();
                    out[0].to_plain_array_view::<f32>().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                };
                assert_eq!(run(&rewritten), run(&plain), "{} at {t} frames", r.name);
            }
        }
    }

    #[test]
    fn the_symbolic_plan_serving_a_new_length_agrees_with_the_concrete_one() {
        let Some(dir) = default_bundle_dir() else { return };
        let bundle = Bundle::load(&dir).unwrap();
        let models = Models::load(&dir, &bundle).unwrap();
        for r in models.regions() {
            let x = Array2::from_shape_fn((r.n_in(), 202), |(c, j)| 0.4 + 0.3 * ((c + j) as f32 * 0.07).sin());
            let symbolic = r.run_symbolic(x.view()).unwrap();
            r.warm(&[202]).unwrap();
            let concrete = r.run(x.view()).unwrap();
            let worst = (&symbolic - &concrete).iter().fold(0.0f32, |m, d| m.max(d.abs()));
            assert!(worst < 1e-5, "{}: symbolic and concrete plans differ by {worst}", r.name());
        }
    }
}
