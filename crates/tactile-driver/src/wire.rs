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

use tactile_msgs::builtin_interfaces::msg::Time;
use tactile_msgs::cdr::{self, CdrReader, Endian, Limits, Primitive};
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
