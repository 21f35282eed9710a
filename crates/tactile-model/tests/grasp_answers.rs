//! What a grasp-relative properties model publishes through `Models::predict_frame_into`:
//! from which frame of a grasp it answers (the later of the model's training frames and
//! `Answering::answer_after_s`), and that the grasp's estimate is the running mean of the
//! frames' own outputs (of their log-odds by default, of their probabilities if asked),
//! begun anew with every grasp.

use candle_core::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile_core::{GraspPhase, InputConfig, InputMode};
use tactile_layout::Layout;
use tactile_model::{
    Answering, Arch, Backend, Estimate, Model, Models, NetConfig, Predictions, PropertyHead, Task,
};

const MS: u64 = 1_000_000;

/// A random architecture IV properties model with the contract's labels and `head`.
fn property_model(layout: &Layout, head: PropertyHead, seed: u64) -> Model {
    let labels: Vec<String> = tactile_core::PROPERTY_LABELS
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut config = NetConfig::new(Arch::IV, labels.len());
    config.property_head = head;
    Model::new_random(layout, config, Task::Properties, labels, seed, &Device::Cpu).unwrap()
}

/// A random properties model with `head`, trained (it says) on grasp-relative frames from
/// 0.2 s after the reference, saved in `dir`.
fn relative_model(
    dir: &std::path::Path,
    layout: &Layout,
    head: PropertyHead,
) -> std::path::PathBuf {
    let mut m = property_model(layout, head, 5);
    let mut input = InputConfig::new(InputMode::GraspRelative);
    input.answer_after_s = 0.2;
    m.info.input = input;
    let path = dir.join(format!("relative-{}.safetensors", head.name()));
    m.save(&path).unwrap();
    path
}

/// One frame of the stream: stamp, touching, values.
type Frame = (u64, bool, Vec<f32>);

/// 100 Hz: 10 idle frames, a 3 s grasp, 0.3 s released, a 2 s grasp; every frame's taxels
/// drawn at random (the same for every caller).
fn stream(layout: &Layout) -> Vec<Frame> {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut frames = Vec::new();
    let mut t = 1000 * MS;
    for (count, touching) in [(10, false), (300, true), (30, false), (200, true)] {
        for _ in 0..count {
            let data: Vec<f32> = (0..layout.len())
                .map(|_| rng.random::<f32>() * 0.3)
                .collect();
            frames.push((t, touching, data));
            t += 10 * MS;
        }
    }
    frames
}

/// Per frame: the published properties (empty when not answered), the estimate's frames and
/// the phase.
fn run(models: &mut Models, frames: &[Frame]) -> Vec<(Vec<f32>, u64, Option<GraspPhase>)> {
    let mut p = Predictions::default();
    frames
        .iter()
        .map(|(t, touching, data)| {
            models
                .predict_frame_into(data, *t, *touching, &mut p)
                .unwrap();
            (p.properties.clone(), p.estimate_frames, p.grasp)
        })
        .collect()
}

fn load(path: &std::path::Path, layout: &Layout, answering: Answering) -> Models {
    Models::load(None, Some(path), layout, Backend::Fast)
        .unwrap()
        .with_answering(answering, layout)
        .unwrap()
}

#[test]
fn a_grasp_is_answered_from_its_answer_time_with_the_running_mean_of_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let path = relative_model(dir.path(), &layout, PropertyHead::Sigmoid);
    let frames = stream(&layout);

    // The defaults: from 1.5 s after the reference, the grasp's mean.
    let defaults = Models::load(None, Some(&path), &layout, Backend::Fast).unwrap();
    assert_eq!(defaults.answering(), Answering::default());
    assert_eq!(defaults.answering().estimate, Estimate::GraspMean);
    assert_eq!(defaults.answer_after_s(), Some(1.5));

    // Asked for less than the model's 0.2 s, it answers from 0.2 s: frame 10 + 30 + 20.
    let frame = Answering {
        answer_after_s: 0.05,
        estimate: Estimate::Frame,
    };
    let mut per_frame = load(&path, &layout, frame);
    assert_eq!(per_frame.answer_after_s(), Some(0.2));
    let own = run(&mut per_frame, &frames);
    let answered: Vec<usize> = (0..own.len()).filter(|&i| !own[i].0.is_empty()).collect();
    assert_eq!(answered.first(), Some(&60));
    assert!(own[..60].iter().all(|o| o.0.is_empty()));
    assert_eq!(own[59].2, Some(GraspPhase::Referenced));
    assert_eq!(own[60].2, Some(GraspPhase::Ready));
    // The second grasp begins at frame 340: reference at 370, answers from 390.
    assert!(own[310..390].iter().all(|o| o.0.is_empty()));
    assert!(!own[390].0.is_empty());
    assert_eq!(answered.len(), (310 - 60) + (540 - 390));

    // The grasp's means: every answer is the mean of the frame answers of its grasp so far,
    // of their log-odds (the default) or of their probabilities.
    let mut published = Vec::new();
    for (estimate, mean_of) in [
        (Estimate::GraspMean, log_odds_mean as fn(&[f64]) -> f64),
        (Estimate::GraspMeanProbability, probability_mean),
    ] {
        let answering = Answering {
            answer_after_s: 0.0,
            estimate,
        };
        let means = run(&mut load(&path, &layout, answering), &frames);
        check_grasp_means(&means, &own, mean_of, &format!("{estimate}"));
        published.push(means);
    }
    // The two means are not the same answers.
    let most = published[0]
        .iter()
        .zip(&published[1])
        .flat_map(|(l, p)| l.0.iter().zip(&p.0).map(|(a, b)| (a - b).abs()))
        .fold(0f32, f32::max);
    assert!(
        most > 1e-3,
        "the log-odds and probability means differ by {most} at most"
    );

    // Asked for 1.0 s: the first answer 1.0 s after the reference (frame 40 + 100).
    let later = Answering {
        answer_after_s: 1.0,
        estimate: Estimate::Frame,
    };
    let mut late = load(&path, &layout, later);
    assert_eq!(late.answer_after_s(), Some(1.0));
    let l = run(&mut late, &frames);
    let first = (0..l.len()).find(|&i| !l[i].0.is_empty());
    assert_eq!(first, Some(140));
    assert_eq!(l[140].0, own[140].0);

    // A time that is not a number of seconds is refused, naming it.
    let bad = Answering {
        answer_after_s: f64::NAN,
        estimate: Estimate::GraspMean,
    };
    let err = Models::load(None, Some(&path), &layout, Backend::Fast)
        .unwrap()
        .with_answering(bad, &layout)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("answer after NaN s"), "{err}");
}

/// The mean of probabilities `ps`.
fn probability_mean(ps: &[f64]) -> f64 {
    ps.iter().sum::<f64>() / ps.len() as f64
}

/// The probability of the mean log-odds of `ps`, each kept 1e-6 from 0 and 1.
fn log_odds_mean(ps: &[f64]) -> f64 {
    let m = ps
        .iter()
        .map(|p| {
            let p = p.clamp(1e-6, 1.0 - 1e-6);
            (p / (1.0 - p)).ln()
        })
        .sum::<f64>()
        / ps.len() as f64;
    1.0 / (1.0 + (-m).exp())
}

/// Checks that every answer of the grasps of `stream` (frames 60-309 and 390-539) is
/// `mean_of` its grasp's frame answers so far (`own`), and the first the frame's own.
fn check_grasp_means(
    means: &[(Vec<f32>, u64, Option<GraspPhase>)],
    own: &[(Vec<f32>, u64, Option<GraspPhase>)],
    mean_of: fn(&[f64]) -> f64,
    what: &str,
) {
    for grasp in [60..310, 390..540] {
        let mut seen: Vec<Vec<f64>> = vec![Vec::new(); 9];
        for (n, i) in grasp.clone().enumerate() {
            let (published, count, _) = &means[i];
            assert_eq!(*count, n as u64 + 1, "{what}: frame {i}");
            for (s, v) in seen.iter_mut().zip(&own[i].0) {
                s.push(f64::from(*v));
            }
            assert_eq!(published.len(), 9, "{what}: frame {i}");
            for (l, (&p, s)) in published.iter().zip(&seen).enumerate() {
                let expected = mean_of(s);
                assert!(
                    (f64::from(p) - expected).abs() < 1e-5,
                    "{what}: frame {i} output {l}: {p} against the mean {expected}"
                );
            }
        }
        assert_eq!(
            means[grasp.start].0, own[grasp.start].0,
            "{what}: the first answer is the frame's own"
        );
    }
    // The frames differ, so the mean does: the published answer is not the frame's.
    assert_ne!(means[200].0, own[200].0, "{what}");
    assert!(means
        .iter()
        .zip(own)
        .all(|(m, o)| m.0.is_empty() == o.0.is_empty()));
}

/// A softmax per property: the grasp's mean is each level's mean log-probability, then the
/// property's softmax, so each property's three answers still sum to one.
#[test]
fn a_softmax_model_is_answered_with_the_softmax_of_its_mean_log_probabilities() {
    let dir = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let path = relative_model(dir.path(), &layout, PropertyHead::Softmax);
    let frames = stream(&layout);
    let at = |estimate| Answering {
        answer_after_s: 0.0,
        estimate,
    };
    let own = run(&mut load(&path, &layout, at(Estimate::Frame)), &frames);
    let means = run(&mut load(&path, &layout, at(Estimate::GraspMean)), &frames);
    let mut checked = 0;
    for grasp in [60..310, 390..540] {
        let mut logs = [0f64; 9];
        for (n, i) in grasp.clone().enumerate() {
            for (s, v) in logs.iter_mut().zip(&own[i].0) {
                *s += f64::from(*v).max(1e-6).ln();
            }
            for g in 0..3 {
                let mean: Vec<f64> = (0..3).map(|k| logs[3 * g + k] / (n + 1) as f64).collect();
                let sum: f64 = mean.iter().map(|l| l.exp()).sum();
                let published = &means[i].0[3 * g..3 * g + 3];
                let total: f32 = published.iter().sum();
                assert!(
                    (total - 1.0).abs() < 1e-5,
                    "frame {i} property {g}: {total}"
                );
                for (p, l) in published.iter().zip(&mean) {
                    let expected = l.exp() / sum;
                    assert!(
                        (f64::from(*p) - expected).abs() < 1e-5,
                        "frame {i} property {g}: {p} against {expected}"
                    );
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 3 * (250 + 150));
}

#[test]
fn a_frame_input_model_answers_every_frame_with_its_own_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let m = property_model(&layout, PropertyHead::Sigmoid, 6);
    let path = dir.path().join("frame.safetensors");
    m.save(&path).unwrap();
    let mut models = load(&path, &layout, Answering::default());
    assert_eq!(models.answer_after_s(), None);
    let frames = stream(&layout);
    let out = run(&mut models, &frames);
    for ((_, _, data), (published, count, phase)) in frames.iter().zip(&out) {
        let expected = m.predict(data).unwrap();
        assert_eq!(published.len(), 9);
        for (p, e) in published.iter().zip(&expected) {
            assert!((p - e).abs() < 1e-4, "{p} against {e}");
        }
        assert_eq!((*count, *phase), (0, None));
    }
}
