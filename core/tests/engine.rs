#![allow(non_snake_case)]
//! The whole online loop on the analytic room: zero allocations after warm-up in every mode,
//! bit-identical labels and TSDF for 1 and 2 threads and across runs, typed errors for a
//! missing or mismatched model, accuracy with exact 2D labels, and capacity exhaustion
//! mid-stream. Tests share a counting allocator, so they run one at a time (SERIAL).

use svseg_test_support::room;

use svseg_test_support::counting_alloc::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;
#[cfg(feature = "rayon")]
use counting_alloc::counted_pool;
use counting_alloc::{allocations, serial};
use room::Shot;

use nalgebra::Point3;
use svseg_core::engine::{Clock, Engine, FrameReport};
use svseg_core::labels::LabelImage;
use svseg_core::model::{Architecture, Model, ModelWeights};
use svseg_core::segment::Mode;
use svseg_core::{Config, Error, Frame};

/// A clock that never moves: reports stay comparable across runs.
struct Frozen;
impl Clock for Frozen {
    fn now_us(&self) -> u64 {
        0
    }
}

fn config(mode: Mode) -> Config {
    let mut c = Config::with_voxel_size(0.02);
    c.map.max_blocks = 1 << 13;
    c.labels.keyframes.every_n_frames = 1;
    c.supervoxel.max_surface_voxels = 1 << 17;
    c.supervoxel.max_working_voxels = 1 << 16;
    c.supervoxel.max_changed_voxels = 1 << 16;
    c.supervoxel.max_supervoxels = 2048;
    c.segment.mode = mode;
    c.segment.temporal_window = 3;
    c
}

/// Random weights over the ScanNet-20 classes (enough to exercise every stage).
fn seeded(k: u32, classes: u32, seed: u32) -> Model {
    Model::new(&seeded_weights(k, classes, seed)).unwrap()
}

fn seeded_weights(k: u32, classes: u32, seed: u32) -> ModelWeights {
    let mut w = ModelWeights::seeded(Architecture::paper(k, classes), seed);
    let ids = &svseg_core::labels::SCANNET20_NYU40;
    w.class_map_nyu40 = ids.iter().copied().cycle().take(classes as usize).collect();
    w
}

fn model() -> Model {
    seeded(10, 20, 4)
}

/// Random weights that read the supervoxel Bayes posterior, with the residual label path.
fn posterior_model() -> Model {
    let mut w = seeded_weights(10, 20, 4);
    w.label_path = svseg_core::model::LabelPath {
        weighting: svseg_core::model::LabelWeighting::Posterior,
        residual_alpha: 1.0,
    };
    Model::new(&w).unwrap()
}

/// The label weighting comes from the model: unset it follows the model (a posterior model
/// fuses per voxel by Bayes, so the engine keeps a semantic arena), set to the model's it is
/// accepted, set to another it is refused before anything is allocated.
#[test]
fn the_label_weighting_follows_the_model_and_a_contrary_setting_is_refused() {
    use svseg_core::labels::LabelFusionMode;
    use svseg_core::model::LabelWeighting;
    let c = config(Mode::SvConv);
    let posterior = posterior_model();
    assert_eq!(
        c.label_weighting(Some(&posterior)),
        Ok(LabelWeighting::Posterior)
    );
    assert_eq!(c.label_fusion(Some(&posterior)), Ok(LabelFusionMode::Bayes));
    assert_eq!(c.label_weighting(None), Ok(LabelWeighting::FusionWeight));
    assert_eq!(c.label_fusion(None), Ok(LabelFusionMode::MaxPool));
    assert!(Engine::new(c.clone(), Some(posterior_model()), Frozen)
        .unwrap()
        .semantic()
        .is_some());
    let mut same = c.clone();
    same.segment.label_weighting = Some(LabelWeighting::Posterior);
    assert!(Engine::new(same, Some(posterior_model()), Frozen).is_ok());
    let mut contrary = c;
    contrary.segment.label_weighting = Some(LabelWeighting::FusionWeight);
    assert!(matches!(
        Engine::new(contrary, Some(posterior_model()), Frozen),
        Err(svseg_core::Error::InvalidConfig(field)) if field.starts_with("segment.label_weighting")
    ));
}

fn engine(c: Config) -> Engine<Frozen> {
    let m = c.segment.mode.needs_model().then(model);
    Engine::new(c, m, Frozen).unwrap()
}

/// The modes under test: every mode with the random model, and svconv with the posterior one.
fn engines() -> impl Iterator<Item = (String, Config, Option<Model>)> {
    let each = Mode::ALL.into_iter().map(|mode| {
        let c = config(mode);
        (mode.name().to_string(), c, mode.needs_model().then(model))
    });
    let posterior = (
        "svconv posterior".to_string(),
        config(Mode::SvConv),
        Some(posterior_model()),
    );
    each.chain(core::iter::once(posterior))
}

fn step(e: &mut Engine<Frozen>, s: &Shot) -> FrameReport {
    step_with_labels(e, s, true)
}

/// One frame of `s`, with its 2D labels or without any.
fn step_with_labels(e: &mut Engine<Frozen>, s: &Shot, with_labels: bool) -> FrameReport {
    let frame = Frame {
        depth: &s.depth,
        depth_unit_m: 0.001,
        colour: Some(&s.colour),
        T_W_C: s.pose,
        intrinsics: room::K,
    };
    let labels = LabelImage {
        ids: &s.labels,
        confidence: None,
    };
    e.process(&frame, with_labels.then_some(&labels)).unwrap()
}

/// Output label of every observed voxel near the surface, in map order, with its position.
fn output_labels(e: &Engine<Frozen>) -> Vec<([i32; 3], u8)> {
    let map = e.map();
    let mut out = Vec::new();
    for b in 0..map.block_count() as u32 {
        let c = map.block_coord(b);
        for (i, v) in map.block(b).voxels.iter().enumerate() {
            if v.weight > 0 && v.sdf().abs() < 0.5 {
                let [x, y, z] = svseg_core::Block::local_coords(i);
                let idx = [
                    c[0] * 8 + x as i32,
                    c[1] * 8 + y as i32,
                    c[2] * 8 + z as i32,
                ];
                out.push((idx, e.voxel_label(v)));
            }
        }
    }
    out
}

/// Runs `f` inside a 2-thread rayon pool when the `rayon` feature is on (calls from outside a
/// pool go through rayon's global injector queue, which allocates a block every 63 jobs).
fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    #[cfg(feature = "rayon")]
    {
        counted_pool(2).install(f)
    }
    #[cfg(not(feature = "rayon"))]
    f()
}

#[test]
fn every_mode_allocates_nothing_after_warm_up() {
    let _guard = serial();
    let shots = room::shots(8);
    let mut failures = Vec::new();
    for (name, c, m) in engines() {
        let mode = c.segment.mode;
        let (n, predicted) = in_pool(|| {
            let mut e = Engine::new(c, m, Frozen).unwrap();
            step(&mut e, &shots[0]);
            step(&mut e, &shots[1]);
            let before = allocations();
            let predicted: u32 = shots[2..]
                .iter()
                .map(|s| step(&mut e, s).selection.selected)
                .sum();
            (allocations() - before, predicted)
        });
        if n != 0 {
            failures.push(format!("{name}: {n} allocations in 6 frames"));
        }
        if mode.cluster_method().is_some() {
            assert!(predicted > 50, "{name}: predicted only {predicted}");
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

#[cfg(feature = "rayon")]
#[test]
fn one_and_two_threads_and_two_runs_give_identical_labels_and_tsdf() {
    let _guard = serial();
    let shots = room::shots(10);
    let run = |threads: usize, mode: Mode, posterior: bool| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let m = match posterior {
                true => Some(posterior_model()),
                false => mode.needs_model().then(model),
            };
            let mut e = Engine::new(config(mode), m, Frozen).unwrap();
            let reports: Vec<FrameReport> = shots.iter().map(|s| step(&mut e, s)).collect();
            (e.map().content_hash(), output_labels(&e), reports)
        })
    };
    for (mode, posterior) in [
        (Mode::SvConv, false),
        (Mode::SvConv, true),
        (Mode::Psf, false),
    ] {
        let name = format!("{} (posterior model: {posterior})", mode.name());
        let one = run(1, mode, posterior);
        assert!(one.1.len() > 10_000, "{name}: {} voxels", one.1.len());
        assert!(one.1.iter().any(|&(_, l)| l != 0));
        let two = run(2, mode, posterior);
        assert!(one == two, "{name}: 1 and 2 threads differ");
        assert!(one == run(2, mode, posterior), "{name}: two runs differ");
    }
}

#[test]
fn svconv_without_or_with_a_mismatched_model_is_a_typed_error() {
    let _guard = serial();
    let c = config(Mode::SvConv);
    assert_eq!(
        Engine::new(c.clone(), None, Frozen).err(),
        Some(Error::ModelRequired("svconv"))
    );
    let k8 = seeded(8, 20, 1);
    assert!(matches!(
        Engine::new(c.clone(), Some(k8), Frozen).err(),
        Some(Error::ModelMismatch(_))
    ));
    let m5 = seeded(10, 5, 1);
    assert!(matches!(
        Engine::new(c, Some(m5), Frozen).err(),
        Some(Error::ModelMismatch(_))
    ));
}

#[test]
fn exact_2d_labels_give_accurate_output_labels_in_every_label_mode() {
    let _guard = serial();
    let shots = room::shots(12);
    for mode in [Mode::MaxPool, Mode::Sf, Mode::Psf] {
        let mut e = engine(config(mode));
        shots.iter().for_each(|s| {
            step(&mut e, s);
        });
        let s = e.map().voxel_size_m();
        let labels = output_labels(&e);
        let labelled: Vec<_> = labels.iter().filter(|(_, l)| *l != 0).collect();
        let correct = labelled
            .iter()
            .filter(|(i, l)| {
                let p = Point3::new(i[0] as f32 * s, i[1] as f32 * s, i[2] as f32 * s);
                room::gt_label(p) == *l
            })
            .count();
        let accuracy = correct as f64 / labelled.len().max(1) as f64;
        let coverage = labelled.len() as f64 / labels.len().max(1) as f64;
        eprintln!(
            "{}: accuracy {accuracy:.4} over {} labelled voxels (coverage {coverage:.3})",
            mode.name(),
            labelled.len()
        );
        // Votes land on the one voxel nearest each depth point, so per-voxel modes label about
        // a third of the |sdf| < 0.5 band at 2 cm; psf spreads labels over whole supervoxels.
        // psf spreads labels over whole supervoxels (the on-surface voxels, about half the band).
        let min_coverage = if mode == Mode::Psf { 0.5 } else { 0.25 };
        assert!(
            accuracy > 0.95 && coverage > min_coverage,
            "{}: accuracy {accuracy}, coverage {coverage}",
            mode.name()
        );
    }
}

#[test]
fn exhausted_capacity_mid_stream_keeps_running_and_keeps_committed_labels() {
    let _guard = serial();
    let shots = room::shots(12);
    let mut c = config(Mode::Psf);
    c.supervoxel.max_supervoxels = 64;
    let mut e = engine(c.clone());
    let mut refused_clusters = 0;
    for s in &shots[..4] {
        refused_clusters += step(&mut e, s).supervoxel.cluster.refused_clusters;
    }
    // Block capacity: a map only as large as what the first frames allocated.
    let full_blocks = e.map().block_count() as u32;
    let mut small = c;
    small.map.max_blocks = full_blocks;
    let mut e2 = engine(small);
    for s in &shots[..4] {
        step(&mut e2, s);
    }
    let before: Vec<_> = output_labels(&e2);
    let mut refused_blocks = 0;
    for s in &shots[4..] {
        let r = step(&mut e2, s);
        refused_blocks += r.integration.refused_blocks;
        refused_clusters += r.supervoxel.cluster.refused_clusters;
    }
    assert!(refused_blocks > 0, "later frames must need new blocks");
    assert!(refused_clusters > 0, "64 slots must run out");
    let after: std::collections::HashMap<_, _> = output_labels(&e2).into_iter().collect();
    let lost = before
        .iter()
        .filter(|(i, l)| *l != 0 && after.get(i) == Some(&0))
        .count();
    assert_eq!(
        lost, 0,
        "{lost} committed labels lost after the map filled up"
    );
}

/// With the refresh gate most dirty supervoxels are not predicted again, yet every voxel of a
/// supervoxel with a committed label shows that label, including voxels that joined it after
/// its last prediction.
#[test]
fn members_of_unpredicted_supervoxels_show_their_supervoxels_label() {
    let _guard = serial();
    let shots = room::shots(10);
    for mode in [Mode::SvConv, Mode::Psf] {
        let mut e = engine(config(mode));
        let unchanged: u32 = shots
            .iter()
            .map(|s| step(&mut e, s).selection.unchanged)
            .sum();
        assert!(
            unchanged > 100,
            "{}: {unchanged} dirty not predicted",
            mode.name()
        );
        let (mut checked, mut wrong) = (0, 0);
        for b in 0..e.map().block_count() as u32 {
            for v in e.map().block(b).voxels.iter() {
                let slot = v.supervoxel.checked_sub(1);
                if let Some(label) = slot.and_then(|s| e.supervoxel_label(s)) {
                    checked += 1;
                    wrong += usize::from(e.voxel_label(v) != label);
                }
            }
        }
        assert!(checked > 5_000, "{}: {checked} voxels checked", mode.name());
        assert_eq!(wrong, 0, "{}: {wrong} of {checked} voxels", mode.name());
    }
}

/// The fusion-weighted and posterior label distributions an `InputBuilder` keeps between
/// frames equal those computed afresh, frame after frame, on keyframes and between them: a
/// kept entry is never stale when the network reads it. The posterior is exactly `psf`'s
/// supervoxel distribution.
#[test]
fn kept_weighted_distributions_equal_fresh_ones_and_the_posterior_is_psfs() {
    use svseg_core::model::LabelWeighting;
    use svseg_core::segment::features::{
        FeatureMask, InputBuilder, InputSpec, LabelSource, Neighbourhood,
    };
    use svseg_core::segment::psf::fuse_supervoxel_probabilities;
    let _guard = serial();
    for weighting in [LabelWeighting::FusionWeight, LabelWeighting::Posterior] {
        let mut c = config(Mode::SvConv);
        c.labels.keyframes.every_n_frames = 3;
        c.segment.run_network = false;
        c.segment.label_weighting = Some(weighting);
        let slots = c.supervoxel.max_supervoxels as usize;
        let mut e = Engine::new(c, None, Frozen).unwrap();
        assert_eq!(
            e.semantic().is_some(),
            weighting == LabelWeighting::Posterior
        );
        let spec = InputSpec {
            neighbourhood: Neighbourhood::Adjacent,
            mask: FeatureMask::ALL,
            weighting,
        };
        let (k, f) = (10, 29);
        let mut kept = InputBuilder::new(spec, slots, 20).unwrap();
        let (mut keyframes, mut mixed) = (0, 0);
        for shot in room::shots(12) {
            let report = step(&mut e, &shot);
            keyframes += usize::from(report.labels.keyframe);
            let sv = e.supervoxels().unwrap();
            kept.invalidate(sv.dirty(), report.labels.keyframe);
            let live: Vec<u32> = sv.arena().live_slots().collect();
            let mut d = vec![0.0; live.len() * k * 3];
            let (mut from_kept, mut fresh) =
                (vec![0.0; live.len() * k * f], vec![0.0; live.len() * k * f]);
            let semantic = e.semantic();
            let source = LabelSource {
                map: e.map(),
                semantic,
            };
            kept.build_inputs(sv, source, &live, &mut d, &mut from_kept)
                .unwrap();
            let mut new = InputBuilder::new(spec, slots, 20).unwrap();
            new.build_inputs(sv, source, &live, &mut d, &mut fresh)
                .unwrap();
            assert_eq!(from_kept, fresh, "frame {}", report.frame);
            mixed += fresh
                .chunks_exact(f)
                .filter(|x| x[9..].iter().filter(|&&p| p > 0.01).count() > 1)
                .count();
            if let Some(semantic) = semantic {
                let mut rows = vec![0.0; live.len() * 20];
                let mut evidence = vec![false; live.len()];
                fuse_supervoxel_probabilities(sv, semantic, &live, 20, &mut rows, &mut evidence);
                for ((x, row), has) in fresh.chunks_exact(k * f).zip(rows.chunks(20)).zip(evidence)
                {
                    let p0 = &x[9..f];
                    match has {
                        true => assert_eq!(p0, row),
                        false => assert!(p0.iter().all(|&p| p == 0.0)),
                    }
                }
            }
        }
        assert!((3..12).contains(&keyframes), "{keyframes} keyframes");
        assert!(
            mixed > 0,
            "{weighting:?}: no supervoxel with more than one class"
        );
    }
}

/// `Engine::output_label` with a fill radius: an observed voxel with neither a committed nor
/// a fused label takes the label of a nearest voxel within the radius that has a committed one
/// (checked against every voxel of the cube) or stays unlabelled; a voxel with a label of
/// its own keeps it; radius 0 is the rule of `voxel_label`. Keyframes every 4 frames leave
/// voxels seen only between them without a fused label.
#[test]
fn unlabelled_voxels_take_the_nearest_committed_label_and_labelled_ones_keep_theirs() {
    let _guard = serial();
    let shots = room::shots(8);
    let mut c = config(Mode::SvConv);
    c.labels.keyframes.every_n_frames = 4;
    c.segment.fill_radius_vox = 2;
    let mut e = engine(c.clone());
    for s in &shots {
        step(&mut e, s);
    }
    let map = e.map();
    let (mut own, mut filled, mut unfilled) = (0, 0, 0);
    for (index, _) in output_labels(&e) {
        let v = map.voxel(index).unwrap();
        if e.voxel_label(v) != 0 {
            assert_eq!(e.output_label(index), e.voxel_label(v));
            own += 1;
            continue;
        }
        // The voxels with a committed label within radius 2 and their squared distances.
        let mut near = Vec::new();
        for dz in -2i32..=2 {
            for dy in -2i32..=2 {
                for dx in -2i32..=2 {
                    let d2 = dx * dx + dy * dy + dz * dz;
                    let at = [index[0] + dx, index[1] + dy, index[2] + dz];
                    match map.voxel(at) {
                        Some(n) if d2 <= 4 && n.output_label != 0 => {
                            near.push((d2, n.output_label))
                        }
                        _ => {}
                    }
                }
            }
        }
        let got = e.output_label(index);
        match near.iter().map(|&(d2, _)| d2).min() {
            Some(best) => {
                assert!(
                    near.contains(&(best, got)),
                    "{index:?}: {got} not among {near:?}"
                );
                filled += 1;
            }
            None => {
                assert_eq!(got, 0);
                unfilled += 1;
            }
        }
    }
    assert!(
        own > 0 && filled > 0 && unfilled > 0,
        "own {own}, filled {filled}, unfilled {unfilled}"
    );

    c.segment.fill_radius_vox = 0;
    let mut off = engine(c);
    for s in &shots {
        step(&mut off, s);
    }
    for (index, label) in output_labels(&off) {
        assert_eq!(off.output_label(index), label);
    }
}

/// A supervoxel none of whose members carries a fused 2D label has no label evidence: the
/// modes that read labels commit nothing for it (as `psf`), so the network cannot paint a class
/// no 2D label gave; `svconv-no-2d`, which never reads labels, commits its guesses.
#[test]
fn supervoxels_without_label_evidence_are_not_committed_by_the_label_reading_modes() {
    let _guard = serial();
    let shots = room::shots(6);
    let committed = |mode: Mode, with_labels: bool| {
        let mut e = engine(config(mode));
        for s in &shots {
            step_with_labels(&mut e, s, with_labels);
        }
        output_labels(&e).iter().filter(|(_, l)| *l != 0).count()
    };
    assert_eq!(committed(Mode::SvConv, false), 0);
    assert!(committed(Mode::SvConv, true) > 1_000);
    assert!(committed(Mode::SvConvNo2d, false) > 1_000);
}

/// Without the `gpu` feature, `Compute::Gpu` runs the CPU path and says why; the map is the
/// CPU path's bit for bit.
#[cfg(not(feature = "gpu"))]
#[test]
fn asking_for_the_gpu_without_the_feature_runs_the_cpu_path_and_says_why() {
    use svseg_core::{Compute, ComputeStatus};
    let _guard = serial();
    let shots = room::shots(3);
    let mut on_gpu = config(Mode::Psf);
    on_gpu.compute = Compute::Gpu;
    let mut asked = Engine::new(on_gpu, None, Frozen).unwrap();
    let mut cpu = Engine::new(config(Mode::Psf), None, Frozen).unwrap();
    assert_eq!(cpu.compute(), &ComputeStatus::Cpu);
    match asked.compute() {
        ComputeStatus::CpuFallback { reason } => assert!(reason.contains("`gpu` feature")),
        other => panic!("expected the CPU fallback, got {other:?}"),
    }
    in_pool(|| {
        for s in &shots {
            step(&mut asked, s);
            step(&mut cpu, s);
        }
    });
    assert_eq!(asked.map().content_hash(), cpu.map().content_hash());
}

/// With `Config::tracking` the engine estimates every pose after the first (the rendered poses
/// are not used): within a centimetre of them over the walk, and the loop still allocates
/// nothing after warm-up.
#[test]
fn a_tracking_engine_follows_the_walk_and_allocates_nothing_after_warm_up() {
    let _guard = serial();
    let shots = room::shots(10);
    let mut c = config(Mode::Psf);
    c.tracking = Some(svseg_core::track::TrackingConfig::default());
    let (n, worst) = in_pool(|| {
        let mut e = Engine::new(c, None, Frozen).unwrap();
        let mut worst = 0f32;
        let mut n = 0;
        for (i, s) in shots.iter().enumerate() {
            // Only the first frame's pose anchors the map; the others are deliberately wrong.
            let mut wrong = Shot {
                pose: shots[0].pose,
                ..s.clone()
            };
            if i == 0 {
                wrong.pose = s.pose;
            }
            let before = allocations();
            let r = step(&mut e, &wrong);
            if i >= 2 {
                n += allocations() - before;
            }
            assert_eq!(r.track_lost, None, "frame {i}");
            assert_eq!(r.track_iterations > 0, i > 0, "frame {i}");
            let pose = e.pose().unwrap();
            worst = worst.max((pose.translation.vector - s.pose.translation.vector).norm());
        }
        (n, worst)
    });
    eprintln!("worst position error {:.2} mm", worst * 1e3);
    assert_eq!(n, 0, "allocations after warm-up");
    assert!(worst < 0.01, "{worst}");
}

/// A tracking engine whose first frame brings no depth re-anchors at the next frame's own pose
/// instead of losing every frame against an empty map; bad tracking settings are refused.
#[test]
fn a_tracking_engine_anchors_at_the_first_frame_with_a_surface_and_refuses_bad_settings() {
    let _guard = serial();
    let shots = room::shots(3);
    let mut c = config(Mode::MaxPool);
    c.tracking = Some(svseg_core::track::TrackingConfig::default());
    let mut bad = c.clone();
    bad.tracking.as_mut().unwrap().max_residual_m = f32::NAN;
    assert!(matches!(
        Engine::new(bad, None, Frozen),
        Err(Error::InvalidConfig("tracking.max_residual_m"))
    ));
    let mut e = Engine::new(c, None, Frozen).unwrap();
    let mut blank = shots[0].clone();
    blank.depth.iter_mut().for_each(|d| *d = 0);
    let reports: Vec<_> = in_pool(|| {
        [&blank, &shots[1], &shots[2]]
            .into_iter()
            .map(|s| step(&mut e, s))
            .collect()
    });
    assert_eq!(reports[0].track_lost, None);
    assert_eq!(reports[1].track_iterations, 0, "anchors at its own pose");
    assert!(reports[1].map_blocks > 0);
    assert_eq!(reports[2].track_lost, None);
    assert!(reports[2].track_iterations > 0);
}
