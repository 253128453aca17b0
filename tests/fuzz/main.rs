//! Fuzz harness for every parser: proptest-driven byte mutation of valid seeds built here (no
//! fixtures), fed to the public readers. cargo-fuzz needs nightly and libFuzzer, so the mutation
//! runs as an ordinary test on stable. Each input must return (Ok or a typed error) without a
//! panic, within [`MAX_CASE`] (a watchdog aborts at [`WATCHDOG`] if a call never returns), and
//! without asking the allocator for more than [`ALLOC_CAP`] bytes at once (refused, recorded,
//! and a failure). `SVSEG_FUZZ_ITERS` sets the inputs per parser (default 200, a few thousand in
//! all); the long run is `SVSEG_FUZZ_ITERS=100000 cargo test --release --test fuzz`.

mod seeds;
mod targets;

use svseg_test_support::capped_alloc::{self as allocator, CappedAlloc};
use svseg_test_support::mutate;

#[global_allocator]
static ALLOC: CappedAlloc = CappedAlloc;

use allocator::{largest_request_of_this_thread, reset_this_thread, ALLOC_CAP};
use mutate::{case_strategy, Case};
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Longest a single input may take before it counts as a hang.
const MAX_CASE: Duration = Duration::from_secs(1);
/// A call still running after this is taken as a hang that would never end: abort loudly.
const WATCHDOG: Duration = Duration::from_secs(20);

/// Inputs per parser.
fn iterations() -> u32 {
    std::env::var("SVSEG_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200)
}

/// Start of the running case of each target (nanoseconds since [`epoch`] + 1, 0 = idle).
static RUNNING: [AtomicU64; 64] = [const { AtomicU64::new(0) }; 64];

fn epoch() -> Instant {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    *EPOCH.get_or_init(Instant::now)
}

/// Starts (once) the thread that aborts the binary when a case runs past [`WATCHDOG`]: a hung
/// parser would otherwise stall CI with no message.
fn start_watchdog() {
    static STARTED: OnceLock<()> = OnceLock::new();
    STARTED.get_or_init(|| {
        epoch();
        std::thread::spawn(|| loop {
            std::thread::sleep(Duration::from_millis(200));
            let now = epoch().elapsed().as_nanos() as u64 + 1;
            for (slot, start) in RUNNING.iter().enumerate() {
                let start = start.load(Ordering::SeqCst);
                if start != 0 && now.saturating_sub(start) > WATCHDOG.as_nanos() as u64 {
                    eprintln!(
                        "fuzz: target {} hung for more than {WATCHDOG:?}",
                        targets::ALL[slot].name
                    );
                    std::process::abort();
                }
            }
        });
    });
}

/// Runs one target on `iterations()` mutated inputs; proptest shrinks any failure.
fn fuzz(name: &str) {
    start_watchdog();
    let slot = targets::ALL
        .iter()
        .position(|t| t.name == name)
        .unwrap_or_else(|| panic!("no target {name}"));
    let target = &targets::ALL[slot];
    let state = std::cell::RefCell::new((target.setup)());
    let (seed, hot, repair) = {
        let s = state.borrow();
        (s.seed().to_vec(), s.hot_offsets().to_vec(), s.repair())
    };
    let config = Config {
        cases: iterations(),
        failure_persistence: None,
        max_shrink_iters: 4000,
        ..Config::default()
    };
    assert!(
        state.borrow_mut().run(&seed),
        "{name}: the unmutated seed must read without error"
    );
    let mut runner = TestRunner::new(config);
    let started = Instant::now();
    let result = runner.run(&case_strategy(), |case: Case| {
        let input = mutate::apply(&seed, &case, &hot, repair);
        reset_this_thread();
        let t0 = Instant::now();
        RUNNING[slot].store(epoch().elapsed().as_nanos() as u64 + 1, Ordering::SeqCst);
        let _ = state.borrow_mut().run(&input);
        RUNNING[slot].store(0, Ordering::SeqCst);
        let took = t0.elapsed();
        let largest = largest_request_of_this_thread();
        if largest > ALLOC_CAP {
            return Err(TestCaseError::fail(format!(
                "{name}: asked for {largest} bytes at once (cap {ALLOC_CAP})"
            )));
        }
        if took > MAX_CASE {
            return Err(TestCaseError::fail(format!("{name}: took {took:?}")));
        }
        Ok(())
    });
    eprintln!(
        "fuzz {name}: {} inputs in {:.1} s",
        iterations(),
        started.elapsed().as_secs_f64()
    );
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

macro_rules! fuzz_tests {
    ($($name:ident),* $(,)?) => {
        $(#[test] fn $name() { fuzz(stringify!($name)); })*
        /// Every target has a test (the list in `targets::ALL` and here agree).
        #[test]
        fn every_target_has_a_test() {
            let tests = [$(stringify!($name)),*];
            for t in targets::ALL { assert!(tests.contains(&t.name), "{} has no test", t.name); }
            assert_eq!(tests.len(), targets::ALL.len());
        }
    };
}

fuzz_tests!(
    depth_png,
    colour_jpeg,
    label_png8,
    label_png16,
    labels2d_png,
    confidence_png8,
    confidence_png16,
    pose_txt,
    intrinsics_txt,
    seven_scenes_intrinsics,
    trajectory_log,
    camera_json,
    tum_groundtruth,
    tum_depth_list,
    sens,
    npy_vertices,
    npy_labels,
    pointcept_coord,
    pointcept_segment,
    ply_binary,
    ply_ascii,
    eval_txt,
    eval_npy,
    weights_f32,
    weights_f16,
    samples,
);
