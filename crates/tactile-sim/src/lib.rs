//! `tactile sim`: a seeded, deterministic synthetic uSkin/Allegro hand.
//!
//! **The data is synthetic.** The paper's recordings are not public; this simulator stands in
//! for them in tests, the bundled models and the demo. It writes what a real hand would
//! publish, as real messages into real rosbag2 bags: `xela_server_ros2/msg/SensStream` on
//! the layout's tactile topic and `sensor_msgs/msg/JointState` with the preset's joint names,
//! one MCAP bag per trial, and the label manifest `trials.csv` beside them (with the
//! optional `object` and `hand` columns: the object's name, `seed-<hand seed>`). Every bag says
//! `synthetic: true` in its `metadata.yaml` `custom_data`, with `object` and `hand_seed`.
//!
//! See `objects` for the objects, `trial` for the physics and `sensor` for the raw counts.
//! The same seed gives byte-identical output.

pub mod drawn;
pub mod hand;
pub mod objects;
pub mod rig;
pub mod sensor;
pub mod surface;
pub mod trial;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile_bag::{BagWriter, TopicId, TopicSpec, WriteOptions};
use tactile_dataset::{Manifest, Task, Trial, TrialLabel};
use tactile_layout::{Layout, Preset};
use tactile_msgs::builtin_interfaces::msg::Time;
use tactile_msgs::cdr::Endian;
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::std_msgs::msg::Header;
use tactile_msgs::xela_server_ros2::msg::{SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

use hand::HandGeom;
use objects::ObjectSpec;
use sensor::{gauss, TaxelSensor, NOISE_COUNTS};
use trial::{Motion, PatchField, TrialPlan};

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("output folder {0} exists and is not empty")]
    OutputNotEmpty(PathBuf),
    #[error("unknown object {name:?} (known: {known})")]
    UnknownObject { name: String, known: String },
    /// Drawn objects asked for where they do not apply.
    #[error("drawn objects: {0}")]
    DrawnObjects(&'static str),
    #[error("{0}")]
    Bag(#[from] tactile_bag::BagError),
    #[error("layout {layout}: {reason}")]
    Layout { layout: String, reason: String },
    /// The bundled object table does not parse (a bug: the tests parse it).
    #[error("{file}, line {line}: {reason}")]
    ObjectTable {
        file: &'static str,
        line: usize,
        reason: String,
    },
}

pub type Result<T> = std::result::Result<T, SimError>;

/// Options of [`simulate`].
#[derive(Debug, Clone)]
pub struct SimOptions {
    pub task: Task,
    /// Seeds the trials (poses, grips, noise).
    pub seed: u64,
    /// Seeds the hand: each taxel's baseline, sensitivity and crosstalk. One physical hand
    /// keeps them across recordings, and a model is trained for one hand, so new trials for
    /// an existing model keep this and change `seed`.
    pub hand_seed: u64,
    /// Trials per object; default 30 (object) or 2 (properties), the paper's counts.
    pub trials_per_object: Option<usize>,
    /// Only these objects (names), in catalogue order.
    pub objects: Option<Vec<String>>,
    /// Property objects drawn at random instead of the catalogue's ([`drawn`]).
    pub drawn_objects: Option<DrawnObjects>,
    /// Shorten every trial to at most this many tactile messages (for quick tests).
    pub max_steps: Option<usize>,
    /// Make every trial exactly this many tactile messages long (long recordings: the motion
    /// goes on until just before the end).
    pub steps: Option<usize>,
    pub layout: Arc<Layout>,
    pub preset: Preset,
    pub threads: usize,
}

impl SimOptions {
    pub fn new(task: Task, layout: Arc<Layout>, preset: Preset) -> SimOptions {
        SimOptions {
            task,
            seed: 1,
            hand_seed: 1,
            trials_per_object: None,
            objects: None,
            drawn_objects: None,
            max_steps: None,
            steps: None,
            layout,
            preset,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct SimReport {
    pub trials: usize,
    pub tactile_messages: u64,
    pub joint_messages: u64,
}

/// How many property objects to draw, and from which seed ([`drawn::drawn_property_objects`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DrawnObjects {
    pub count: usize,
    pub seed: u64,
}

/// One object with its label, as the simulator runs it.
#[derive(Debug, Clone)]
struct Subject {
    spec: ObjectSpec,
    label: TrialLabel,
}

fn subjects(task: Task) -> Result<Vec<Subject>> {
    Ok(match task {
        Task::Object => objects::recognition_objects()
            .into_iter()
            .map(|spec| Subject {
                label: TrialLabel::Object(spec.name.to_string()),
                spec,
            })
            .collect(),
        Task::Properties => objects::property_objects()?
            .iter()
            .map(|p| Subject {
                label: TrialLabel::Properties(p.levels),
                spec: p.spec.clone(),
            })
            .collect(),
    })
}

/// Names of the objects of a task, in catalogue order. Empty if the bundled property table
/// does not parse, which the tests rule out; [`simulate`] reports that as
/// [`SimError::ObjectTable`].
pub fn object_names(task: Task) -> Vec<String> {
    subjects(task).map_or_else(
        |_| Vec::new(),
        |s| s.into_iter().map(|s| s.spec.name).collect(),
    )
}

/// Derives an independent stream seed.
fn stream_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let mut x = seed
        ^ stream.wrapping_mul(0xd6e8_feb8_6659_fd93)
        ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x ^= x >> 31;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^ (x >> 29)
}

/// How far [`simulate`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimProgress {
    /// Trials written.
    pub trials_done: usize,
    pub trials: usize,
    /// Tactile messages written, counted every [`PROGRESS_STEPS`] inside a trial.
    pub messages: u64,
}

/// Inside a trial, progress is told every this many tactile messages (a long `--steps`
/// recording shows that it moves).
pub const PROGRESS_STEPS: usize = 10_000;

/// Writes the corpus into `out` (created; must be absent or empty). `progress` is called
/// after each trial and every [`PROGRESS_STEPS`] tactile messages inside one.
pub fn simulate(
    out: &Path,
    opts: &SimOptions,
    progress: &(dyn Fn(SimProgress) + Sync),
) -> Result<SimReport> {
    prepare_output(out)?;
    let layout = &opts.layout;
    if layout.channels().len() != 3 {
        return Err(SimError::Layout {
            layout: layout.name().into(),
            reason: "the simulator makes 3-axis taxels".into(),
        });
    }
    let subjects = chosen_subjects(opts)?;
    let per_object = opts.trials_per_object.unwrap_or(match opts.task {
        Task::Object => 30,
        Task::Properties => 2,
    });
    let mut jobs: Vec<Job> = Vec::new();
    for s in &subjects {
        for k in 0..per_object {
            jobs.push((jobs.len(), s, k));
        }
    }
    let ctx = Ctx::new(opts);
    let results = ctx.run(out, &jobs, progress);
    finish(out, opts, &jobs, results)
}

/// Creates `out`, or checks that it is empty.
fn prepare_output(out: &Path) -> Result<()> {
    let io = |source| SimError::Io {
        path: out.to_path_buf(),
        source,
    };
    if out.exists() {
        if std::fs::read_dir(out).map_err(io)?.next().is_some() {
            return Err(SimError::OutputNotEmpty(out.to_path_buf()));
        }
    } else {
        std::fs::create_dir_all(out).map_err(io)?;
    }
    Ok(())
}

/// The task's objects, only those `opts.objects` names if it names any.
fn chosen_subjects(opts: &SimOptions) -> Result<Vec<Subject>> {
    if let Some(drawn) = opts.drawn_objects {
        if opts.task != Task::Properties {
            return Err(SimError::DrawnObjects(
                "only the properties task draws objects",
            ));
        }
        if opts.objects.is_some() {
            return Err(SimError::DrawnObjects(
                "named catalogue objects and drawn objects do not mix",
            ));
        }
        return Ok(drawn::drawn_property_objects(drawn.count, drawn.seed)
            .into_iter()
            .map(|p| Subject {
                label: TrialLabel::Properties(p.levels),
                spec: p.spec,
            })
            .collect());
    }
    let mut subjects = subjects(opts.task)?;
    if let Some(names) = &opts.objects {
        let known: Vec<&str> = subjects.iter().map(|s| s.spec.name.as_str()).collect();
        for n in names {
            if !known.contains(&n.as_str()) {
                return Err(SimError::UnknownObject {
                    name: n.clone(),
                    known: known.join(", "),
                });
            }
        }
        subjects.retain(|s| names.contains(&s.spec.name));
    }
    Ok(subjects)
}

/// One trial to write: its index in the corpus, its object, and its number for the object.
type Job<'s> = (usize, &'s Subject, usize);
/// Per trial, once written: its (tactile, joint) message counts.
type Slot = Mutex<Option<Result<(u64, u64)>>>;

/// Adds up the trials' message counts (or returns the first failed trial's error, in corpus
/// order) and writes the manifest.
fn finish(out: &Path, opts: &SimOptions, jobs: &[Job], results: Vec<Slot>) -> Result<SimReport> {
    let mut report = SimReport {
        trials: jobs.len(),
        ..SimReport::default()
    };
    let mut trials = Vec::new();
    for (i, slot) in results.into_iter().enumerate() {
        let (tm, jm) = slot.into_inner().ok().flatten().unwrap_or(Ok((0, 0)))?;
        report.tactile_messages += tm;
        report.joint_messages += jm;
        let (_, subject, k) = jobs[i];
        trials.push(Trial {
            bag: bag_name(subject, k),
            label: subject.label.clone(),
            line: i + 2,
            // Object and hand identity (an object task's label already is the object).
            object: (opts.task == Task::Properties).then(|| subject.spec.name.clone()),
            hand: Some(hand_name(opts.hand_seed)),
        });
    }
    let manifest = Manifest {
        folder: out.to_path_buf(),
        task: opts.task,
        trials,
    };
    let path = out.join(tactile_dataset::manifest::FILE_NAME);
    std::fs::write(&path, manifest.to_csv()).map_err(|source| SimError::Io { path, source })?;
    Ok(report)
}

/// The name of the simulated hand of a hand seed, in `trials.csv`'s `hand` column (the
/// dataset builder derives the same name from a bag's `hand_seed` metadata).
pub fn hand_name(hand_seed: u64) -> String {
    format!("seed-{hand_seed}")
}

fn bag_name(subject: &Subject, k: usize) -> String {
    format!("{}_{k:02}", subject.spec.name)
}

/// The simulated hand every trial of a corpus shares.
struct Ctx<'a> {
    opts: &'a SimOptions,
    hand: HandGeom,
    fields: Vec<PatchField>,
    sensors: Vec<Vec<TaxelSensor>>,
    limits: Vec<(f32, f32)>,
}

/// A trial's slow sensor errors: per taxel axis, a temperature offset and a drift rate.
struct Drift {
    offsets: Vec<Vec<[f32; 3]>>,
    rates: Vec<Vec<[f32; 3]>>,
}

impl Drift {
    /// Offset of taxel `kx` of patch `p` at `t`, counts.
    fn at(&self, p: usize, kx: usize, t: f32) -> [f32; 3] {
        let o = self.offsets[p][kx];
        let d = self.rates[p][kx];
        [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t]
    }
}

/// The joint states of a trial, written as they fall due.
struct JointStream<'a> {
    topic: TopicId,
    names: &'a [String],
    /// Stamp of the trial's start, ns.
    t0_ns: u64,
    /// No joint state at or after this, s.
    duration: f32,
    /// When the next joint state is due, and the period, s.
    next: f32,
    period: f32,
    /// The last state written: its time and angles.
    last_q: Option<(f32, Vec<f32>)>,
    count: u64,
}

impl JointStream<'_> {
    /// Writes the joint states due at or before `t`.
    fn write_due(
        &mut self,
        writer: &mut BagWriter,
        plan: &TrialPlan,
        rng: &mut ChaCha8Rng,
        t: f32,
    ) -> Result<()> {
        while self.next <= t && self.next < self.duration {
            let tj = self.next + gauss(rng, 0.0004).clamp(-0.002, 0.002);
            let q = plan.joints(tj, rng);
            let velocity = match &self.last_q {
                Some((tp, qp)) if tj > *tp => q
                    .iter()
                    .zip(qp)
                    .map(|(a, b)| ((a - b) / (tj - tp)) as f64)
                    .collect(),
                _ => vec![0.0; q.len()],
            };
            let stamp_ns = self.t0_ns + (tj.max(0.0) as f64 * 1e9) as u64;
            let msg = JointState {
                header: Header {
                    stamp: stamp(stamp_ns),
                    frame_id: String::new(),
                },
                name: self.names.to_vec(),
                position: q.iter().map(|&v| v as f64).collect(),
                velocity,
                effort: Vec::new(),
            };
            let latency = rng.random_range(200_000u64..900_000);
            writer.write(
                self.topic,
                stamp_ns + latency,
                &msg.encode_cdr(Endian::Little),
            )?;
            self.count += 1;
            self.last_q = Some((tj, q));
            self.next += self.period;
        }
        Ok(())
    }
}

/// A ROS time from nanoseconds since the epoch.
fn stamp(ns: u64) -> Time {
    Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

impl<'a> Ctx<'a> {
    /// The hand of `opts`: its geometry, pressure grids, joint limits, and the taxel
    /// characteristics its hand seed gives.
    fn new(opts: &'a SimOptions) -> Ctx<'a> {
        let layout = &opts.layout;
        let hand = HandGeom::new(layout);
        let fields: Vec<PatchField> = hand.patches.iter().map(PatchField::new).collect();
        // The same physical hand for every trial of a seed: fixed taxel characteristics.
        let mut hand_rng = ChaCha8Rng::seed_from_u64(stream_seed(opts.hand_seed, 1, 0));
        let sensors: Vec<Vec<TaxelSensor>> = hand
            .patches
            .iter()
            .map(|p| {
                p.taxels
                    .iter()
                    .map(|_| TaxelSensor::random(&mut hand_rng))
                    .collect()
            })
            .collect();
        let limits: Vec<(f32, f32)> = layout
            .joints()
            .iter()
            .map(|j| (j.lower as f32, j.upper as f32))
            .collect();
        Ctx {
            opts,
            hand,
            fields,
            sensors,
            limits,
        }
    }

    /// Writes the trials of `jobs` on `opts.threads` threads; returns each one's result.
    fn run(&self, out: &Path, jobs: &[Job], progress: &(dyn Fn(SimProgress) + Sync)) -> Vec<Slot> {
        let total = jobs.len();
        let next = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        let messages = AtomicU64::new(0);
        let tell = |trials_done: usize, new_messages: u64| {
            progress(SimProgress {
                trials_done,
                trials: total,
                messages: messages.fetch_add(new_messages, Ordering::Relaxed) + new_messages,
            })
        };
        let results: Vec<Slot> = (0..total).map(|_| Mutex::new(None)).collect();
        std::thread::scope(|scope| {
            for _ in 0..self.opts.threads.clamp(1, total.max(1)) {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= total {
                        break;
                    }
                    let (index, subject, k) = jobs[i];
                    let on_steps = || tell(done.load(Ordering::Relaxed), PROGRESS_STEPS as u64);
                    let r = self.write_trial(out, index, subject, k, &on_steps);
                    // The messages of the trial past its last report.
                    let rest = r
                        .as_ref()
                        .map_or(0, |(tactile, _)| *tactile % PROGRESS_STEPS as u64);
                    if let Ok(mut slot) = results[i].lock() {
                        *slot = Some(r);
                    }
                    tell(done.fetch_add(1, Ordering::Relaxed) + 1, rest);
                });
            }
        });
        results
    }

    /// Simulates and writes one trial; returns (tactile, joint) message counts. `on_steps`
    /// is called after every [`PROGRESS_STEPS`] tactile messages.
    fn write_trial(
        &self,
        out: &Path,
        index: usize,
        subject: &Subject,
        k: usize,
        on_steps: &dyn Fn(),
    ) -> Result<(u64, u64)> {
        let opts = self.opts;
        let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(opts.seed, 2, index as u64));
        let motion = match opts.task {
            Task::Object => Motion::Squish,
            Task::Properties => Motion::PinchToPower,
        };
        let mut plan = trial::plan(&subject.spec, motion, &self.hand, &self.limits, &mut rng);
        let mut state = plan.initial_state();
        let rate_hz = match opts.task {
            Task::Object => 30.0,
            Task::Properties => 100.0,
        };
        if let Some(n) = opts.steps {
            plan.set_duration(n as f32 / rate_hz);
        }
        let mut steps = (plan.duration_s * rate_hz).round() as usize;
        if let Some(m) = opts.max_steps {
            steps = steps.min(m);
        }
        let duration = steps as f32 / rate_hz;
        let (mut writer, tactile, joints) =
            self.open_bag(&out.join(bag_name(subject, k)), &subject.spec.name)?;
        // Per trial: a temperature offset and a drift rate per taxel axis.
        let drift = Drift {
            offsets: self.per_taxel_axis(&mut rng, [60.0, 60.0, 90.0]),
            rates: self.per_taxel_axis(&mut rng, [8.0, 8.0, 15.0]),
        };

        // Deterministic wall-clock-like stamps: a fixed epoch plus the trial's index.
        let t0_ns: u64 = 1_700_000_000_000_000_000 + index as u64 * 1_000_000_000_000;
        let mut joint_states = JointStream {
            topic: joints,
            names: &opts.preset.joint_names,
            t0_ns,
            duration,
            next: 0.0,
            period: 0.01,
            last_q: None,
            count: 0,
        };
        let mut n_tactile = 0u64;
        let mut t_prev = 0.0f32;
        for step in 0..steps {
            let jitter = gauss(&mut rng, 0.0008).clamp(-0.003, 0.003);
            // The first tactile message comes just after the first joint state.
            let t = 0.005 + step as f32 / rate_hz + jitter;
            // Joint states due before this tactile message.
            joint_states.write_due(&mut writer, &plan, &mut rng, t)?;
            let dt = (t - t_prev).max(1e-4);
            t_prev = t;
            let forces = plan.forces(t, dt, &self.hand, &self.fields, &mut state);
            let stamp_ns = t0_ns + (t as f64 * 1e9) as u64;
            let msg = self.tactile_message(step, t, stamp_ns, &forces, &drift, &mut rng);
            let latency = rng.random_range(300_000u64..1_500_000);
            writer.write(tactile, stamp_ns + latency, &msg.encode_cdr(Endian::Little))?;
            n_tactile += 1;
            if (step + 1) % PROGRESS_STEPS == 0 {
                on_steps();
            }
        }
        writer.finish()?;
        Ok((n_tactile, joint_states.count))
    }

    /// Creates a trial's bag at `path`, with its metadata (`object`: what the hand holds),
    /// and its tactile and joint topics.
    fn open_bag(&self, path: &Path, object: &str) -> Result<(BagWriter, TopicId, TopicId)> {
        let opts = self.opts;
        let mut custom = BTreeMap::new();
        custom.insert("synthetic".to_string(), "true".to_string());
        custom.insert(
            "generator".to_string(),
            format!(
                "tactile sim {} (synthetic data, not a recording)",
                env!("CARGO_PKG_VERSION")
            ),
        );
        custom.insert("task".to_string(), opts.task.to_string());
        custom.insert("object".to_string(), object.to_string());
        custom.insert("seed".to_string(), opts.seed.to_string());
        custom.insert("hand_seed".to_string(), opts.hand_seed.to_string());
        let mut writer = BagWriter::create(
            path,
            WriteOptions {
                custom_data: custom,
                ..WriteOptions::default()
            },
        )?;
        let tactile = writer.add_topic(TopicSpec::new(
            &opts.preset.tactile_topic,
            SensStream::TYPE_NAME,
            SensStream::DEFINITION,
            tactile_bag::default_qos_profile_yaml(false),
        ))?;
        let joints = writer.add_topic(TopicSpec::new(
            &opts.preset.joint_topic,
            JointState::TYPE_NAME,
            JointState::DEFINITION,
            tactile_bag::default_qos_profile_yaml(true),
        ))?;
        Ok((writer, tactile, joints))
    }

    /// One Gaussian draw per taxel axis, of standard deviation `sigma` (per axis).
    fn per_taxel_axis(&self, rng: &mut ChaCha8Rng, sigma: [f32; 3]) -> Vec<Vec<[f32; 3]>> {
        self.sensors
            .iter()
            .map(|p| {
                p.iter()
                    .map(|_| {
                        [
                            gauss(rng, sigma[0]),
                            gauss(rng, sigma[1]),
                            gauss(rng, sigma[2]),
                        ]
                    })
                    .collect()
            })
            .collect()
    }

    /// The tactile message of step `step` at `t`: the forces as raw counts, with the trial's
    /// drift and fresh noise.
    fn tactile_message(
        &self,
        step: usize,
        t: f32,
        stamp_ns: u64,
        forces: &[Vec<[f32; 3]>],
        drift: &Drift,
        rng: &mut ChaCha8Rng,
    ) -> SensStream {
        let sensors = self
            .hand
            .patches
            .iter()
            .enumerate()
            .map(|(p, geom)| SensorFull {
                message: step as u32,
                time: stamp_ns as f64 * 1e-9,
                model: if geom.is_tip {
                    "uSCu".into()
                } else {
                    "uSPa44".into()
                },
                sensor_pos: geom.sensor_pos,
                taxels: forces[p]
                    .iter()
                    .enumerate()
                    .map(|(kx, f)| {
                        let offset = drift.at(p, kx, t);
                        let noise = [
                            gauss(rng, NOISE_COUNTS),
                            gauss(rng, NOISE_COUNTS),
                            gauss(rng, NOISE_COUNTS),
                        ];
                        let c = self.sensors[p][kx].counts(*f, offset, noise);
                        Taxel {
                            x: c[0],
                            y: c[1],
                            z: c[2],
                        }
                    })
                    .collect(),
                forces: Vec::new(),
            })
            .collect();
        SensStream { sensors }
    }
}

#[cfg(test)]
mod tests;
