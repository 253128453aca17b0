//! The memory budget against what `Engine::new` really allocates, and the refusal of a
//! configuration above `Config::memory_limit_bytes` before anything is allocated. A global
//! allocator counts the live bytes of the test thread (tests take a lock: one at a time).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicIsize, Ordering};
use std::sync::Mutex;
use svseg_core::model::{Architecture, LabelPath, LabelWeighting, Model, ModelWeights};
use svseg_core::{Clock, Config, Engine, Error, MemoryBudget, Mode};

struct LiveBytes;
static LIVE: AtomicIsize = AtomicIsize::new(0);
static SERIAL: Mutex<()> = Mutex::new(());
thread_local! {
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn note(delta: isize) {
    if COUNTED.with(Cell::get) {
        LIVE.fetch_add(delta, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for LiveBytes {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note(l.size() as isize);
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note(l.size() as isize);
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        note(-(l.size() as isize));
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note(n as isize - l.size() as isize);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOCATOR: LiveBytes = LiveBytes;

struct Frozen;
impl Clock for Frozen {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Live bytes `f` leaves allocated on this thread, and its result.
fn live_bytes<T>(f: impl FnOnce() -> T) -> (isize, T) {
    COUNTED.with(|c| c.set(true));
    let before = LIVE.load(Ordering::SeqCst);
    let out = f();
    let after = LIVE.load(Ordering::SeqCst);
    COUNTED.with(|c| c.set(false));
    (after - before, out)
}

/// Random weights over K neighbours and the ScanNet-20 classes.
fn model(k: usize, weighting: LabelWeighting) -> Model {
    let mut w = ModelWeights::seeded(Architecture::paper(k as u32, 20), 4);
    w.class_map_nyu40 = svseg_core::labels::SCANNET20_NYU40.to_vec();
    w.label_path = LabelPath {
        weighting,
        residual_alpha: 1.0,
    };
    Model::new(&w).unwrap()
}

/// A change to a configuration.
type Edit = fn(&mut Config);

/// Every mode at 2 cm, svconv with each capacity doubled, halved or set odd, and the defaults.
fn configs() -> Vec<(String, Config, Option<LabelWeighting>)> {
    let base = |mode: Mode| {
        let mut c = Config::with_voxel_size(0.02);
        c.map.max_blocks = 1 << 12;
        c.supervoxel.max_surface_voxels = 1 << 17;
        c.supervoxel.max_supervoxels = 1 << 11;
        c.segment.mode = mode;
        c
    };
    let mut out: Vec<_> = Mode::ALL
        .into_iter()
        .map(|m| {
            (
                m.name().to_string(),
                base(m),
                m.needs_model().then_some(LabelWeighting::FusionWeight),
            )
        })
        .collect();
    let posterior = Some(LabelWeighting::Posterior);
    out.push(("svconv posterior".into(), base(Mode::SvConv), posterior));
    let edits: [(&str, Edit); 8] = [
        ("blocks 3001", |c| c.map.max_blocks = 3001),
        ("blocks x4", |c| c.map.max_blocks *= 4),
        ("surface x2", |c| c.supervoxel.max_surface_voxels *= 2),
        ("supervoxels 777", |c| c.supervoxel.max_supervoxels = 777),
        ("working x2", |c| c.supervoxel.max_working_voxels *= 2),
        ("changed x4", |c| c.supervoxel.max_changed_voxels *= 4),
        ("predicted 1000, batch 100", |c| {
            c.segment.max_predicted = 1000;
            c.segment.batch = 100;
        }),
        ("K 6", |c| c.supervoxel.k_neighbours = 6),
    ];
    for (name, edit) in edits {
        let mut c = base(Mode::SvConv);
        edit(&mut c);
        out.push((format!("svconv {name}"), c, posterior));
    }
    // The desktop row of README's budget table: the defaults (1 cm, 65,536 blocks).
    out.push(("svconv defaults".into(), Config::default(), posterior));
    let mut sf = base(Mode::Sf);
    sf.labels.sf_max_voxels = 12345;
    out.push(("sf voxels 12345".into(), sf, None));
    // Eviction's tables and record buffers (the record holds a block's Bayes share).
    for mode in [Mode::MaxPool, Mode::Sf, Mode::SvConv] {
        let mut c = base(mode);
        c.eviction = Some(svseg_core::evict::EvictionConfig::default());
        let weighting = mode.needs_model().then_some(LabelWeighting::Posterior);
        out.push((format!("{} evicting", mode.name()), c, weighting));
    }
    out
}

#[test]
fn the_budget_is_what_engine_new_allocates_within_a_tenth_of_a_percent() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (name, config, weighting) in configs() {
        let model = weighting.map(|w| model(config.supervoxel.k_neighbours, w));
        let budget = MemoryBudget::of(&config, model.as_ref()).unwrap();
        let (live, engine) = live_bytes(|| Engine::new(config, model, Frozen).unwrap());
        let expected = budget.total_bytes() as f64;
        let error = (live as f64 - expected).abs();
        assert!(
            error <= 0.001 * expected,
            "{name}: Engine::new holds {live} bytes, the budget says {expected} ({budget:?})"
        );
        drop(engine);
    }
}

#[test]
fn a_configuration_above_the_limit_is_refused_with_its_size_before_any_allocation() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut config = Config::default();
    config.map.max_blocks = 1 << 28; // 2 TiB of voxels: above the default 8 GiB limit
    let needed = MemoryBudget::of(&config, None).unwrap().total_bytes() as u64;
    assert!(needed > 1 << 41, "{needed}");
    let (live, result) = live_bytes(|| Engine::new(config.clone(), None, Frozen).map(drop));
    assert_eq!(
        result,
        Err(Error::MemoryBudget {
            needed_bytes: needed,
            limit_bytes: 8 << 30
        })
    );
    assert_eq!(live, 0, "a refused configuration leaves nothing allocated");

    // The limit is a setting: psf at the default capacities fits 1 GiB, and not 100 MiB.
    let mut config = Config::default();
    config.segment.mode = Mode::Psf;
    let needed = MemoryBudget::of(&config, None).unwrap().total_bytes() as u64;
    config.memory_limit_bytes = 1 << 30;
    assert!(Engine::new(config.clone(), None, Frozen).is_ok());
    config.memory_limit_bytes = 100 << 20;
    let refused = Engine::new(config, None, Frozen).map(drop);
    assert_eq!(
        refused,
        Err(Error::MemoryBudget {
            needed_bytes: needed,
            limit_bytes: 100 << 20
        })
    );
}

/// The tracker holds what `Tracker::memory_bytes` says once it has tracked a frame, for two
/// image sizes (odd sides included), and nothing more on the next frame.
#[test]
fn the_trackers_buffers_are_its_memory_bytes() {
    use svseg_core::track::{Tracker, TrackingConfig};
    use svseg_core::{Frame, Intrinsics, Pose, VoxelMap};
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let config = Config::with_voxel_size(0.04);
    let map = VoxelMap::new(&config.map).unwrap();
    for (width, height) in [(640, 480), (321, 239)] {
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
            width,
            height,
        };
        let depth = vec![1500u16; k.pixel_count()];
        let colour = vec![[90u8, 120, 30]; k.pixel_count()];
        let frame = Frame {
            depth: &depth,
            depth_unit_m: 0.001,
            colour: Some(&colour),
            T_W_C: Pose::identity(),
            intrinsics: k,
        };
        let tracking = TrackingConfig {
            photometric_weight: 0.033,
            ..TrackingConfig::default()
        };
        let track = |t: &mut Tracker| {
            t.track(
                &map,
                &frame,
                &Pose::identity(),
                &config.integration,
                &tracking,
            )
            .unwrap()
        };
        // A first call outside the count starts the thread pool (with `rayon`).
        track(&mut Tracker::new());
        let (live, mut tracker) = live_bytes(|| {
            let mut t = Tracker::new();
            track(&mut t);
            t
        });
        assert_eq!(
            live as usize,
            Tracker::memory_bytes(&k),
            "{width} × {height}"
        );
        let (again, _) = live_bytes(|| track(&mut tracker));
        assert_eq!(again, 0);
    }
}
