//! Reading the two input messages without building them.
//!
//! `SensStream::decode_cdr_with` and `JointState::decode_cdr_with` build the whole message:
//! a `String` and two vectors per sensor, a `String` per joint name, four vectors. The driver
//! needs a few fields of each, so it walks the bytes instead, into buffers it keeps from one
//! message to the next: after the first messages it allocates nothing.
//!
//! A walk checks exactly what the owned decode checks, in the same order (every length
//! against the [`Limits`] and the remaining bytes, alignment, string terminators and UTF-8,
//! the fields it does not keep included), so it accepts the same bytes and refuses the rest
//! with the same [`CdrError`]. `tests` and the `cdr_sens_stream` / `cdr_joint_state` fuzz
//! targets hold it to that against the generated decoders.

use std::ops::Range;
use std::sync::{Arc, Mutex};

use serde::de::{DeserializeSeed, Deserializer};

use tactile_msgs::builtin_interfaces::msg::Time;
use tactile_msgs::cdr::{self, CdrError, CdrReader, Endian, Limits, Primitive};
use tactile_msgs::xela_server_ros2::msg::{SensorFull, Taxel};
use tactile_msgs::RosMessage;

/// One sensor of a walked `SensStream`: the fields the driver uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorView {
    pub sensor_pos: u8,
    /// `SensorFull::time`, seconds.
    pub time: f64,
    /// Where its taxels are in [`SensStreamView::all_taxels`].
    taxels: (usize, usize),
}

/// A walked `xela_server_ros2/msg/SensStream`: per sensor its position, time and taxels
/// (the model string and the forces are checked, not kept).
#[derive(Debug, Clone, Default)]
pub struct SensStreamView {
    sensors: Vec<SensorView>,
    taxels: Vec<Taxel>,
}

impl SensStreamView {
    pub fn new() -> SensStreamView {
        SensStreamView::default()
    }

    /// Walks one CDR payload (with its encapsulation header), replacing what was held.
    /// On error the view holds no meaningful message.
    pub fn parse(&mut self, bytes: &[u8], limits: &Limits) -> cdr::Result<()> {
        self.sensors.clear();
        self.taxels.clear();
        let mut r = CdrReader::new(bytes, limits)?;
        let n = r.read_sequence_len(<SensorFull as RosMessage>::CDR_MIN_SIZE, u32::MAX)?;
        for _ in 0..n {
            let _message = r.read::<u32>()?;
            let time = r.read::<f64>()?;
            let _model = r.read_str_bounded(u32::MAX)?;
            let sensor_pos = r.read::<u8>()?;
            let count = r.read_sequence_len(6, u32::MAX)?;
            let block = r.read_block(2, count * 6)?;
            let endian = r.endian();
            let start = self.taxels.len();
            self.taxels
                .extend(block.chunks_exact(6).map(|c| taxel(c, endian)));
            let forces = r.read_sequence_len(12, u32::MAX)?;
            r.read_block(4, forces * 12)?;
            self.sensors.push(SensorView {
                sensor_pos,
                time,
                taxels: (start, count),
            });
        }
        Ok(())
    }

    pub fn sensors(&self) -> &[SensorView] {
        &self.sensors
    }

    /// The taxels of one of [`Self::sensors`].
    pub fn taxels(&self, sensor: &SensorView) -> &[Taxel] {
        let (start, len) = sensor.taxels;
        self.taxels.get(start..start + len).unwrap_or(&[])
    }

    /// The taxels of every sensor, in message order.
    pub fn all_taxels(&self) -> &[Taxel] {
        &self.taxels
    }
}

#[inline(always)]
fn taxel(c: &[u8], e: Endian) -> Taxel {
    Taxel {
        x: <u16 as Primitive>::from_wire(&c[0..2], e),
        y: <u16 as Primitive>::from_wire(&c[2..4], e),
        z: <u16 as Primitive>::from_wire(&c[4..6], e),
    }
}

/// A walked `sensor_msgs/msg/JointState`: the header stamp, the names and the positions (the
/// frame id, velocities and efforts are checked, not kept).
#[derive(Debug, Clone, Default)]
pub struct JointStateView {
    pub stamp: Time,
    /// Every name, one after another; [`Self::name`] cuts them out.
    name_text: String,
    names: Vec<Range<usize>>,
    positions: Vec<f64>,
    /// Lengths of the `velocity` and `effort` sequences.
    pub velocity_len: usize,
    pub effort_len: usize,
}

impl JointStateView {
    pub fn new() -> JointStateView {
        JointStateView::default()
    }

    /// Walks one CDR payload (with its encapsulation header), replacing what was held.
    /// On error the view holds no meaningful message.
    pub fn parse(&mut self, bytes: &[u8], limits: &Limits) -> cdr::Result<()> {
        self.name_text.clear();
        self.names.clear();
        self.positions.clear();
        self.velocity_len = 0;
        self.effort_len = 0;
        let mut r = CdrReader::new(bytes, limits)?;
        self.stamp = Time {
            sec: r.read::<i32>()?,
            nanosec: r.read::<u32>()?,
        };
        let _frame_id = r.read_str_bounded(u32::MAX)?;
        let n = r.read_sequence_len(4, u32::MAX)?;
        for _ in 0..n {
            let name = r.read_str_bounded(u32::MAX)?;
            let start = self.name_text.len();
            self.name_text.push_str(name);
            self.names.push(start..self.name_text.len());
        }
        let n = r.read_sequence_len(8, u32::MAX)?;
        let endian = r.endian();
        self.positions.extend(
            r.read_block(8, n * 8)?
                .chunks_exact(8)
                .map(|c| <f64 as Primitive>::from_wire(c, endian)),
        );
        self.velocity_len = r.read_sequence_len(8, u32::MAX)?;
        r.read_block(8, self.velocity_len * 8)?;
        self.effort_len = r.read_sequence_len(8, u32::MAX)?;
        r.read_block(8, self.effort_len * 8)?;
        Ok(())
    }

    pub fn name_count(&self) -> usize {
        self.names.len()
    }

    /// Name `i` (in message order); empty past the end.
    pub fn name(&self, i: usize) -> &str {
        self.names
            .get(i)
            .and_then(|r| self.name_text.get(r.clone()))
            .unwrap_or("")
    }

    pub fn names(&self) -> impl ExactSizeIterator<Item = &str> + '_ {
        (0..self.names.len()).map(|i| self.name(i))
    }

    pub fn positions(&self) -> &[f64] {
        &self.positions
    }
}

// ---------------------------------------------------------------------------------------
// The same views filled through serde

/// What decoding one sample into a view through serde gave: `Ok`, the view holds the
/// message; else why it was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decoded(pub cdr::Result<()>);

/// Fills a [`SensStreamView`] from a serde CDR deserializer: what a ros2-client subscription
/// (`Subscription::async_stream_seed`) hands its seed, RustDDS's deserializer over the
/// sample, in the sample's byte order. The checks are the walk's (the limits, string
/// terminators and UTF-8, the fields not kept), so it accepts and refuses the same plain-CDR
/// bytes; a refusal names its reason but not its byte position, and the deserializer's own
/// errors (the input ended, ...) come back as [`CdrError::Deserializer`]. The seed never
/// fails towards the deserializer: each sample is handed on, [`Decoded`] saying whether the
/// view holds it, so that the driver counts every refusal.
///
/// One difference from the walk: RustDDS hands a parameter-list encapsulation (PL_CDR) to
/// the same deserializer, which the walk refuses by its header.
#[derive(Debug, Clone)]
pub struct SensStreamSeed {
    view: Arc<Mutex<SensStreamView>>,
    limits: Limits,
}

/// Fills a [`JointStateView`] from a serde CDR deserializer, as [`SensStreamSeed`] does.
#[derive(Debug, Clone)]
pub struct JointStateSeed {
    view: Arc<Mutex<JointStateView>>,
    limits: Limits,
}

impl SensStreamSeed {
    pub fn new(view: Arc<Mutex<SensStreamView>>, limits: Limits) -> Self {
        SensStreamSeed { view, limits }
    }
}

impl JointStateSeed {
    pub fn new(view: Arc<Mutex<JointStateView>>, limits: Limits) -> Self {
        JointStateSeed { view, limits }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl<'de> DeserializeSeed<'de> for SensStreamSeed {
    type Value = Decoded;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Decoded, D::Error> {
        let mut view = lock(&self.view);
        view.sensors.clear();
        view.taxels.clear();
        let mut st = fill::State::new(&mut *view, self.limits);
        let r = d.deserialize_tuple(2, fill::StreamV(&mut st));
        Ok(st.outcome(r))
    }
}

impl<'de> DeserializeSeed<'de> for JointStateSeed {
    type Value = Decoded;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Decoded, D::Error> {
        let mut view = lock(&self.view);
        view.name_text.clear();
        view.names.clear();
        view.positions.clear();
        view.velocity_len = 0;
        view.effort_len = 0;
        let mut st = fill::State::new(&mut *view, self.limits);
        let r = d.deserialize_tuple(11, fill::JointV(&mut st));
        Ok(st.outcome(r))
    }
}

/// The visitors: each CDR sequence is a serde tuple of its elements, after its count.
mod fill {
    use std::marker::PhantomData;

    use serde::de::{self, Deserialize, DeserializeSeed, Deserializer, SeqAccess, Visitor};

    use super::*;

    /// One decode: the view, the limits, and a refusal of ours (serde carries only the
    /// deserializer's error type back up).
    pub(super) struct State<'a, V> {
        view: &'a mut V,
        limits: Limits,
        refused: Option<CdrError>,
    }

    impl<'a, V> State<'a, V> {
        pub(super) fn new(view: &'a mut V, limits: Limits) -> Self {
            State {
                view,
                limits,
                refused: None,
            }
        }

        pub(super) fn outcome<E: de::Error>(self, r: Result<(), E>) -> Decoded {
            Decoded(match r {
                Ok(()) => Ok(()),
                Err(e) => Err(self.refused.unwrap_or_else(|| CdrError::Deserializer {
                    reason: e.to_string(),
                })),
            })
        }
    }

    fn refuse<E: de::Error>(refused: &mut Option<CdrError>, e: CdrError) -> E {
        let text = e.to_string();
        *refused = Some(e);
        E::custom(text)
    }

    /// A sequence count, checked against the limits.
    fn count<'de, A: SeqAccess<'de>, V>(
        seq: &mut A,
        st: &mut State<'_, V>,
    ) -> Result<usize, A::Error> {
        let len: u32 = next(seq)?;
        if len > st.limits.max_sequence_len {
            let limit = st.limits.max_sequence_len;
            return Err(refuse(
                &mut st.refused,
                CdrError::SequenceTooLong { len, limit },
            ));
        }
        Ok(len as usize)
    }

    fn next<'de, T: Deserialize<'de>, A: SeqAccess<'de>>(seq: &mut A) -> Result<T, A::Error> {
        seq.next_element()?
            .ok_or_else(|| de::Error::custom("a message ended early"))
    }

    fn next_seed<'de, S: DeserializeSeed<'de>, A: SeqAccess<'de>>(
        seq: &mut A,
        seed: S,
    ) -> Result<S::Value, A::Error> {
        seq.next_element_seed(seed)?
            .ok_or_else(|| de::Error::custom("a message ended early"))
    }

    macro_rules! expecting {
        () => {
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a CDR message")
            }
        };
    }

    /// A CDR string (its length with the NUL, then the bytes), checked as the walk checks it;
    /// its text appended to `sink` when there is one.
    struct Str<'s> {
        max_len: u32,
        sink: Option<&'s mut String>,
        refused: &'s mut Option<CdrError>,
    }

    impl<'de> DeserializeSeed<'de> for Str<'_> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            d.deserialize_bytes(self)
        }
    }

    impl<'de> Visitor<'de> for Str<'_> {
        type Value = ();
        expecting!();
        fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<(), E> {
            let Some((&last, text)) = v.split_last() else {
                return Ok(());
            };
            let chars = u32::try_from(text.len()).unwrap_or(u32::MAX);
            if chars > self.max_len {
                let e = CdrError::StringTooLong {
                    len: chars,
                    limit: self.max_len,
                };
                return Err(refuse(self.refused, e));
            }
            if last != 0 {
                let reason = "a string does not end with NUL".to_string();
                return Err(refuse(self.refused, CdrError::Deserializer { reason }));
            }
            let Ok(text) = std::str::from_utf8(text) else {
                let reason = "a string is not valid UTF-8".to_string();
                return Err(refuse(self.refused, CdrError::Deserializer { reason }));
            };
            if let Some(sink) = self.sink {
                sink.push_str(text);
            }
            Ok(())
        }
    }

    /// `n` elements of `T`, each handed to `keep`.
    struct Elements<T, F> {
        n: usize,
        keep: F,
        _t: PhantomData<T>,
    }

    fn elements<T, F>(n: usize, keep: F) -> Elements<T, F> {
        Elements {
            n,
            keep,
            _t: PhantomData,
        }
    }

    impl<'de, T: Deserialize<'de>, F: FnMut(T)> DeserializeSeed<'de> for Elements<T, F> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            let n = self.n;
            d.deserialize_tuple(n, self)
        }
    }

    impl<'de, T: Deserialize<'de>, F: FnMut(T)> Visitor<'de> for Elements<T, F> {
        type Value = ();
        expecting!();
        fn visit_seq<A: SeqAccess<'de>>(mut self, mut seq: A) -> Result<(), A::Error> {
            for _ in 0..self.n {
                (self.keep)(next(&mut seq)?);
            }
            Ok(())
        }
    }

    /// `SensStream`: the sensors' count, then the sensors.
    pub(super) struct StreamV<'s, 'a>(pub &'s mut State<'a, SensStreamView>);

    impl<'de> Visitor<'de> for StreamV<'_, '_> {
        type Value = ();
        expecting!();
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            let n = count(&mut seq, self.0)?;
            next_seed(&mut seq, Sensors(self.0, n))
        }
    }

    struct Sensors<'s, 'a>(&'s mut State<'a, SensStreamView>, usize);

    impl<'de> DeserializeSeed<'de> for Sensors<'_, '_> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            let n = self.1;
            d.deserialize_tuple(n, self)
        }
    }

    impl<'de> Visitor<'de> for Sensors<'_, '_> {
        type Value = ();
        expecting!();
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            for _ in 0..self.1 {
                next_seed(&mut seq, Sensor(&mut *self.0))?;
            }
            Ok(())
        }
    }

    /// `SensorFull`: message, time, model, sensor_pos, taxels, forces.
    struct Sensor<'s, 'a>(&'s mut State<'a, SensStreamView>);

    impl<'de> DeserializeSeed<'de> for Sensor<'_, '_> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            d.deserialize_tuple(8, self)
        }
    }

    impl<'de> Visitor<'de> for Sensor<'_, '_> {
        type Value = ();
        expecting!();
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            let st = self.0;
            let _message: u32 = next(&mut seq)?;
            let time: f64 = next(&mut seq)?;
            let max_len = st.limits.max_string_len;
            next_seed(
                &mut seq,
                Str {
                    max_len,
                    sink: None,
                    refused: &mut st.refused,
                },
            )?;
            let sensor_pos: u8 = next(&mut seq)?;
            let n = count(&mut seq, st)?;
            let start = st.view.taxels.len();
            let taxels = &mut st.view.taxels;
            next_seed(
                &mut seq,
                elements(3 * n, {
                    let mut xyz = [0u16; 3];
                    let mut k = 0;
                    move |v: u16| {
                        xyz[k] = v;
                        k = (k + 1) % 3;
                        if k == 0 {
                            taxels.push(Taxel {
                                x: xyz[0],
                                y: xyz[1],
                                z: xyz[2],
                            });
                        }
                    }
                }),
            )?;
            let forces = count(&mut seq, st)?;
            next_seed(&mut seq, elements(3 * forces, |_: f32| {}))?;
            st.view.sensors.push(SensorView {
                sensor_pos,
                time,
                taxels: (start, n),
            });
            Ok(())
        }
    }

    /// `JointState`: header (stamp, frame_id), name, position, velocity, effort.
    pub(super) struct JointV<'s, 'a>(pub &'s mut State<'a, JointStateView>);

    impl<'de> Visitor<'de> for JointV<'_, '_> {
        type Value = ();
        expecting!();
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            let st = self.0;
            st.view.stamp = Time {
                sec: next(&mut seq)?,
                nanosec: next(&mut seq)?,
            };
            let max_len = st.limits.max_string_len;
            next_seed(
                &mut seq,
                Str {
                    max_len,
                    sink: None,
                    refused: &mut st.refused,
                },
            )?;
            let n = count(&mut seq, st)?;
            next_seed(&mut seq, Names(&mut *st, n))?;
            let n = count(&mut seq, st)?;
            let positions = &mut st.view.positions;
            next_seed(&mut seq, elements(n, |q: f64| positions.push(q)))?;
            let n = count(&mut seq, st)?;
            next_seed(&mut seq, elements(n, |_: f64| {}))?;
            st.view.velocity_len = n;
            let n = count(&mut seq, st)?;
            next_seed(&mut seq, elements(n, |_: f64| {}))?;
            st.view.effort_len = n;
            Ok(())
        }
    }

    struct Names<'s, 'a>(&'s mut State<'a, JointStateView>, usize);

    impl<'de> DeserializeSeed<'de> for Names<'_, '_> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            let n = self.1;
            d.deserialize_tuple(n, self)
        }
    }

    impl<'de> Visitor<'de> for Names<'_, '_> {
        type Value = ();
        expecting!();
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            let st = self.0;
            for _ in 0..self.1 {
                let start = st.view.name_text.len();
                let max_len = st.limits.max_string_len;
                next_seed(
                    &mut seq,
                    Str {
                        max_len,
                        sink: Some(&mut st.view.name_text),
                        refused: &mut st.refused,
                    },
                )?;
                st.view.names.push(start..st.view.name_text.len());
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tactile_msgs::cdr::CdrError;
    use tactile_msgs::sensor_msgs::msg::JointState;
    use tactile_msgs::std_msgs::msg::Header;
    use tactile_msgs::xela_server_ros2::msg::{Forces, SensStream};

    /// A small deterministic generator (xorshift64*), so failures replay.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n.max(1)
        }
    }

    fn sens_stream(rng: &mut Rng) -> SensStream {
        let sensors = (0..rng.below(5))
            .map(|i| SensorFull {
                message: rng.next() as u32,
                time: rng.below(1000) as f64 * 0.25,
                model: "uSPa46".chars().take(rng.below(7) as usize).collect(),
                sensor_pos: (i + rng.below(3)) as u8,
                taxels: (0..rng.below(18))
                    .map(|_| Taxel {
                        x: rng.next() as u16,
                        y: rng.next() as u16,
                        z: rng.next() as u16,
                    })
                    .collect(),
                forces: (0..rng.below(4))
                    .map(|_| Forces {
                        x: 0.5,
                        y: -1.0,
                        z: rng.below(9) as f32,
                    })
                    .collect(),
            })
            .collect();
        SensStream { sensors }
    }

    fn joint_state(rng: &mut Rng) -> JointState {
        let n = rng.below(5) as usize;
        JointState {
            header: Header {
                stamp: Time {
                    sec: rng.next() as i32,
                    nanosec: rng.next() as u32,
                },
                frame_id: "hand".chars().take(rng.below(5) as usize).collect(),
            },
            name: (0..n).map(|i| format!("ah_joint{i:02}")).collect(),
            position: (0..n + rng.below(2) as usize)
                .map(|i| i as f64 * 0.1)
                .collect(),
            velocity: (0..rng.below(3)).map(|i| i as f64).collect(),
            effort: (0..rng.below(3)).map(|i| -(i as f64)).collect(),
        }
    }

    /// Valid encodings, then the same with bytes flipped, cut short or with lengths
    /// rewritten: both decoders are run on each.
    fn variants(rng: &mut Rng, valid: Vec<u8>) -> Vec<Vec<u8>> {
        let mut out = vec![valid.clone()];
        for _ in 0..24 {
            let mut b = valid.clone();
            match rng.below(4) {
                0 => {
                    let i = rng.below(b.len() as u64) as usize;
                    b[i] = rng.next() as u8;
                }
                1 => b.truncate(rng.below(b.len() as u64) as usize),
                2 => {
                    // A u32 that may be a length, set to something small or huge.
                    let i = 4 + (rng.below((b.len().saturating_sub(8)) as u64 / 4) as usize) * 4;
                    if i + 4 <= b.len() {
                        let v = [0u32, 1, 2, 16, 255, u32::MAX][rng.below(6) as usize];
                        b[i..i + 4].copy_from_slice(&v.to_le_bytes());
                    }
                }
                _ => {
                    let i = rng.below(b.len() as u64) as usize;
                    b[i] ^= 1 << rng.below(8);
                }
            }
            out.push(b);
        }
        out
    }

    fn limits(rng: &mut Rng) -> Limits {
        if rng.below(4) == 0 {
            Limits {
                max_sequence_len: rng.below(20) as u32,
                max_string_len: rng.below(8) as u32,
            }
        } else {
            Limits::default()
        }
    }

    /// Runs the generated decoder of `M` and `walk` on 400 generated messages (both byte
    /// orders) and 24 corruptions of each, under default and tight limits: both accept, and
    /// then `same` compares what they read, or both refuse with the same error. Each outcome
    /// must occur more than 1 000 times.
    fn walk_agrees<M: RosMessage + std::fmt::Debug>(
        seed: u64,
        make: fn(&mut Rng) -> M,
        mut walk: impl FnMut(&[u8], &Limits) -> cdr::Result<()>,
        same: impl Fn(&M),
    ) {
        let mut rng = Rng(seed);
        let (mut ok, mut refused) = (0, 0);
        for case in 0..400 {
            let msg = make(&mut rng);
            let endian = if case % 3 == 0 {
                Endian::Big
            } else {
                Endian::Little
            };
            for bytes in variants(&mut rng, msg.encode_cdr(endian)) {
                let limits = limits(&mut rng);
                let owned = M::decode_cdr_with(&bytes, &limits);
                let walked = walk(&bytes, &limits);
                match (&owned, &walked) {
                    (Ok(m), Ok(())) => {
                        ok += 1;
                        same(m);
                    }
                    (Err(a), Err(b)) => {
                        refused += 1;
                        assert_eq!(a, b, "case {case}: {bytes:02x?}");
                    }
                    _ => panic!("case {case}: owned {owned:?}, walked {walked:?}: {bytes:02x?}"),
                }
            }
        }
        assert!(
            ok > 1000 && refused > 1000,
            "{ok} accepted, {refused} refused"
        );
    }

    #[test]
    fn sens_stream_walk_agrees_with_the_generated_decoder() {
        let view = std::cell::RefCell::new(SensStreamView::new());
        walk_agrees(
            0x5eed_0001,
            sens_stream,
            |b, l| view.borrow_mut().parse(b, l),
            |m: &SensStream| {
                let view = view.borrow();
                assert_eq!(view.sensors().len(), m.sensors.len());
                for (v, s) in view.sensors().iter().zip(&m.sensors) {
                    assert_eq!(v.sensor_pos, s.sensor_pos);
                    assert_eq!(v.time.to_bits(), s.time.to_bits());
                    assert_eq!(view.taxels(v), &s.taxels[..]);
                }
            },
        );
    }

    #[test]
    fn joint_state_walk_agrees_with_the_generated_decoder() {
        let view = std::cell::RefCell::new(JointStateView::new());
        walk_agrees(
            0x5eed_0002,
            joint_state,
            |b, l| view.borrow_mut().parse(b, l),
            |m: &JointState| {
                let view = view.borrow();
                assert_eq!(view.stamp, m.header.stamp);
                assert!(view.names().eq(m.name.iter().map(String::as_str)));
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(view.positions()), bits(&m.position));
                assert_eq!(view.velocity_len, m.velocity.len());
                assert_eq!(view.effort_len, m.effort.len());
            },
        );
    }

    /// The serde fill over RustDDS's deserializer (`cdr-encoding`, in the header's byte
    /// order) on the walk's inputs: both accept, and then read the same, or both refuse.
    fn fill_agrees<M: RosMessage>(
        seed: u64,
        make: fn(&mut Rng) -> M,
        mut walk: impl FnMut(&[u8], &Limits) -> cdr::Result<()>,
        mut fill: impl FnMut(&[u8], Endian, &Limits) -> Decoded,
        same: impl Fn(),
    ) {
        let mut rng = Rng(seed);
        let (mut ok, mut refused) = (0, 0);
        for case in 0..400 {
            let msg = make(&mut rng);
            let endian = if case % 3 == 0 {
                Endian::Big
            } else {
                Endian::Little
            };
            for bytes in variants(&mut rng, msg.encode_cdr(endian)) {
                let limits = limits(&mut rng);
                // RustDDS gives the seed plain CDR only, without the header.
                let endian = match bytes.get(..4) {
                    Some([0, 0, _, _]) => Endian::Big,
                    Some([0, 1, _, _]) => Endian::Little,
                    _ => continue,
                };
                let walked = walk(&bytes, &limits);
                let filled = fill(&bytes[4..], endian, &limits);
                match (&walked, &filled.0) {
                    (Ok(()), Ok(())) => {
                        ok += 1;
                        same();
                    }
                    (Err(_), Err(_)) => refused += 1,
                    _ => panic!("case {case}: walked {walked:?}, filled {filled:?}: {bytes:02x?}"),
                }
            }
        }
        assert!(
            ok > 1000 && refused > 1000,
            "{ok} accepted, {refused} refused"
        );
    }

    fn through_serde<S: for<'de> DeserializeSeed<'de, Value = Decoded>>(
        body: &[u8],
        endian: Endian,
        seed: S,
    ) -> Decoded {
        use byteorder::{BigEndian, LittleEndian};
        let r = match endian {
            Endian::Little => seed.deserialize(
                &mut cdr_encoding::CdrDeserializer::<LittleEndian>::new(body),
            ),
            Endian::Big => {
                seed.deserialize(&mut cdr_encoding::CdrDeserializer::<BigEndian>::new(body))
            }
        };
        r.expect("the seed never fails towards the deserializer")
    }

    #[test]
    fn sens_stream_filled_through_serde_agrees_with_the_walk() {
        let walked = std::cell::RefCell::new(SensStreamView::new());
        let filled = Arc::new(Mutex::new(SensStreamView::new()));
        fill_agrees(
            0x5eed_0003,
            sens_stream,
            |b, l| walked.borrow_mut().parse(b, l),
            |b, e, l| through_serde(b, e, SensStreamSeed::new(filled.clone(), *l)),
            || {
                let (w, f) = (walked.borrow(), lock(&filled));
                assert_eq!(w.sensors().len(), f.sensors().len());
                for (a, b) in w.sensors().iter().zip(f.sensors()) {
                    assert_eq!(
                        (a.sensor_pos, a.time.to_bits()),
                        (b.sensor_pos, b.time.to_bits())
                    );
                    assert_eq!(w.taxels(a), f.taxels(b));
                }
            },
        );
    }

    #[test]
    fn joint_state_filled_through_serde_agrees_with_the_walk() {
        let walked = std::cell::RefCell::new(JointStateView::new());
        let filled = Arc::new(Mutex::new(JointStateView::new()));
        fill_agrees(
            0x5eed_0004,
            joint_state,
            |b, l| walked.borrow_mut().parse(b, l),
            |b, e, l| through_serde(b, e, JointStateSeed::new(filled.clone(), *l)),
            || {
                let (w, f) = (walked.borrow(), lock(&filled));
                assert_eq!(w.stamp, f.stamp);
                assert!(w.names().eq(f.names()));
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(w.positions()), bits(f.positions()));
                assert_eq!(
                    (w.velocity_len, w.effort_len),
                    (f.velocity_len, f.effort_len)
                );
            },
        );
    }

    #[test]
    fn a_huge_count_is_refused_before_anything_is_kept() {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&1_000_000_000u32.to_le_bytes());
        let mut view = SensStreamView::new();
        assert!(matches!(
            view.parse(&b, &Limits::default()),
            Err(CdrError::SequenceTooLong { .. })
        ));
        assert!(view.sensors().is_empty() && view.all_taxels().is_empty());
    }
}
