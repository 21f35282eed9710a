//! Sans-IO reader and writer for plain CDR (OMG CDR v1, "XCDR1"), the wire format of ROS 2
//! messages on DDS and in rosbag2 bags.
//!
//! Rules implemented here:
//! - a 4-byte encapsulation header: representation id (`00 00` big endian CDR, `00 01` little
//!   endian CDR) and two option bytes (ignored on read, zero on write);
//! - every primitive is aligned to its own size (1, 2, 4 or 8), counted from the first byte
//!   after the header;
//! - a string is a `u32` length that counts the terminating NUL, the bytes, then the NUL (an
//!   empty string is length 1; length 0 is accepted as empty);
//! - a sequence is a `u32` element count then the elements; a fixed array has no count;
//! - nested structures add no alignment or padding of their own.
//!
//! No length prefix read from the wire can drive an allocation past [`Limits`] or past what the
//! remaining bytes could possibly hold. Trailing bytes after a message are not an error
//! (publishers pad payloads to a multiple of 4).

use thiserror::Error;

/// Size of the encapsulation header.
pub const HEADER_LEN: usize = 4;

/// Errors from decoding CDR. Offsets (`at`) count from the first byte of the input, header
/// included.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    /// The input ended before a value (or its alignment padding) was complete.
    #[error("CDR input truncated at byte {at}: need {needed} bytes, {remaining} remain")]
    Truncated {
        needed: usize,
        remaining: usize,
        at: usize,
    },
    /// The representation id is not plain CDR (big or little endian).
    #[error("unsupported CDR encapsulation 0x{id:04x} (only plain CDR 0x0000/0x0001)")]
    BadEncapsulation { id: u16 },
    /// An XCDR2 representation (`0x0006`..=`0x000b`); only XCDR1 plain CDR is supported.
    #[error("XCDR2 encapsulation 0x{id:04x} is not supported (only plain CDR 0x0000/0x0001)")]
    Xcdr2Unsupported { id: u16 },
    /// A sequence count exceeds [`Limits::max_sequence_len`].
    #[error("sequence of {len} elements exceeds the limit of {limit}")]
    SequenceTooLong { len: u32, limit: u32 },
    /// A string length exceeds [`Limits::max_string_len`].
    #[error("string of {len} bytes exceeds the limit of {limit}")]
    StringTooLong { len: u32, limit: u32 },
    /// A bounded string (`string<=N`) or bounded sequence (`T[<=N]`) is longer than its bound.
    #[error("{len} elements exceed the bound of {bound} of the message definition")]
    BoundExceeded { len: u32, bound: u32 },
    /// String bytes are not UTF-8.
    #[error("string at byte {at} is not valid UTF-8")]
    InvalidUtf8 { at: usize },
    /// A string does not end with its NUL terminator.
    #[error("string at byte {at} does not end with NUL")]
    MissingNul { at: usize },
    /// Refused by a serde CDR deserializer (RustDDS's, under a ros2-client subscription),
    /// which says why but not where.
    #[error("CDR: {reason}")]
    Deserializer { reason: String },
    /// A `bool` byte that is neither 0 nor 1.
    #[error("bool at byte {at} has value {value}, not 0 or 1")]
    InvalidBool { value: u8, at: usize },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, CdrError>;

/// Byte order of a CDR payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum Endian {
    /// Representation id `00 00`.
    Big,
    /// Representation id `00 01`, what ROS 2 publishers on x86 and ARM write.
    #[default]
    Little,
}

impl Endian {
    /// The representation id of plain CDR in this byte order.
    pub const fn representation_id(self) -> [u8; 2] {
        match self {
            Endian::Big => [0x00, 0x00],
            Endian::Little => [0x00, 0x01],
        }
    }
}

/// Limits on lengths read from untrusted input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest element count accepted for any sequence.
    pub max_sequence_len: u32,
    /// Largest byte length (without the NUL) accepted for any string.
    pub max_string_len: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_sequence_len: 1 << 20,
            max_string_len: 1 << 20,
        }
    }
}

/// A fixed-size CDR primitive: its size (and alignment) and its byte conversions.
pub trait Primitive: Copy + Sized {
    /// Size in bytes, which is also the alignment.
    const SIZE: usize;
    #[doc(hidden)]
    fn from_wire(bytes: &[u8], endian: Endian) -> Self;
    #[doc(hidden)]
    fn to_wire(self, endian: Endian, out: &mut Vec<u8>);
}

macro_rules! primitive {
    ($($t:ty),*) => {$(
        impl Primitive for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            #[inline(always)]
            fn from_wire(bytes: &[u8], endian: Endian) -> Self {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(bytes);
                match endian {
                    Endian::Little => <$t>::from_le_bytes(a),
                    Endian::Big => <$t>::from_be_bytes(a),
                }
            }
            #[inline(always)]
            fn to_wire(self, endian: Endian, out: &mut Vec<u8>) {
                match endian {
                    Endian::Little => out.extend_from_slice(&self.to_le_bytes()),
                    Endian::Big => out.extend_from_slice(&self.to_be_bytes()),
                }
            }
        }
    )*};
}
primitive!(u8, i8, u16, i16, u32, i32, u64, i64, f32, f64);

/// Reads CDR values from a byte slice; every read checks bounds and alignment.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    /// The payload after the encapsulation header.
    data: &'a [u8],
    /// Read position within `data`; alignment is relative to it.
    pos: usize,
    endian: Endian,
    limits: Limits,
}

impl<'a> CdrReader<'a> {
    /// Reads the encapsulation header and positions the reader after it.
    pub fn new(bytes: &'a [u8], limits: &Limits) -> Result<Self> {
        let Some((header, data)) = bytes.split_first_chunk::<HEADER_LEN>() else {
            return Err(CdrError::Truncated {
                needed: HEADER_LEN,
                remaining: bytes.len(),
                at: 0,
            });
        };
        let id = u16::from_be_bytes([header[0], header[1]]);
        let endian = match id {
            0x0000 => Endian::Big,
            0x0001 => Endian::Little,
            0x0006..=0x000b => return Err(CdrError::Xcdr2Unsupported { id }),
            _ => return Err(CdrError::BadEncapsulation { id }),
        };
        Ok(Self::without_header(data, endian, limits))
    }

    /// A reader over a payload that has no encapsulation header (alignment counts from its
    /// first byte).
    pub fn without_header(data: &'a [u8], endian: Endian, limits: &Limits) -> Self {
        Self {
            data,
            pos: 0,
            endian,
            limits: *limits,
        }
    }

    /// Byte order of the payload.
    pub fn endian(&self) -> Endian {
        self.endian
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Position relative to the start of the payload (after the header).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    #[inline(always)]
    fn truncated(&self, needed: usize) -> CdrError {
        CdrError::Truncated {
            needed,
            remaining: self.remaining(),
            at: self.pos + HEADER_LEN,
        }
    }

    /// Skips padding so the position is a multiple of `n` (a power of two).
    #[inline(always)]
    pub fn align(&mut self, n: usize) -> Result<()> {
        let pad = self.pos.wrapping_neg() & (n - 1);
        if pad > self.remaining() {
            return Err(self.truncated(pad));
        }
        self.pos += pad;
        Ok(())
    }

    #[inline(always)]
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let Some(s) = self.data.get(self.pos..self.pos.saturating_add(n)) else {
            return Err(self.truncated(n));
        };
        self.pos += n;
        Ok(s)
    }

    /// Reads one aligned primitive.
    #[inline(always)]
    pub fn read<T: Primitive>(&mut self) -> Result<T> {
        self.align(T::SIZE)?;
        let s = self.take(T::SIZE)?;
        Ok(T::from_wire(s, self.endian))
    }

    /// Reads a `bool` (one byte, 0 or 1).
    #[inline]
    pub fn read_bool(&mut self) -> Result<bool> {
        let at = self.pos + HEADER_LEN;
        match self.read::<u8>()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::InvalidBool { value, at }),
        }
    }

    /// Reads a string with no bound other than [`Limits::max_string_len`].
    #[inline]
    pub fn read_string(&mut self) -> Result<String> {
        self.read_string_bounded(u32::MAX)
    }

    /// Reads a string of at most `bound` bytes (a `string<=N` field).
    #[inline]
    pub fn read_string_bounded(&mut self, bound: u32) -> Result<String> {
        self.read_str_bounded(bound).map(str::to_owned)
    }

    /// Reads a string of at most `bound` bytes without copying it: the same checks as
    /// [`Self::read_string_bounded`] (limits, bound, NUL terminator, UTF-8), borrowing the
    /// text from the input.
    #[inline]
    pub fn read_str_bounded(&mut self, bound: u32) -> Result<&'a str> {
        let len = self.read::<u32>()?;
        if len == 0 {
            return Ok("");
        }
        let chars = len - 1;
        if chars > self.limits.max_string_len {
            return Err(CdrError::StringTooLong {
                len: chars,
                limit: self.limits.max_string_len,
            });
        }
        if chars > bound {
            return Err(CdrError::BoundExceeded { len: chars, bound });
        }
        let at = self.pos + HEADER_LEN;
        let bytes = self.take(len as usize)?;
        let Some((&0, text)) = bytes.split_last() else {
            return Err(CdrError::MissingNul { at });
        };
        std::str::from_utf8(text).map_err(|_| CdrError::InvalidUtf8 { at })
    }

    /// Reads a sequence count and checks it against the limits, the `bound` of the definition
    /// (`u32::MAX` for none) and the remaining bytes, given that each element needs at least
    /// `min_element_size` bytes (at least 1). After `Ok(n)`, allocating `n` elements is safe.
    #[inline]
    pub fn read_sequence_len(&mut self, min_element_size: usize, bound: u32) -> Result<usize> {
        let len = self.read::<u32>()?;
        if len > self.limits.max_sequence_len {
            return Err(CdrError::SequenceTooLong {
                len,
                limit: self.limits.max_sequence_len,
            });
        }
        if len > bound {
            return Err(CdrError::BoundExceeded { len, bound });
        }
        let n = len as usize;
        let needed = n.saturating_mul(min_element_size.max(1));
        if needed > self.remaining() {
            return Err(self.truncated(needed));
        }
        Ok(n)
    }

    /// Reads a sequence of primitives (`T[]` or `T[<=N]`).
    #[inline]
    pub fn read_sequence<T: Primitive>(&mut self, bound: u32) -> Result<Vec<T>> {
        let n = self.read_sequence_len(T::SIZE, bound)?;
        self.read_elements(n)
    }

    /// Reads a sequence of `bool`.
    pub fn read_bool_sequence(&mut self, bound: u32) -> Result<Vec<bool>> {
        let n = self.read_sequence_len(1, bound)?;
        (0..n).map(|_| self.read_bool()).collect()
    }

    /// Reads a sequence of strings.
    pub fn read_string_sequence(&mut self, bound: u32, string_bound: u32) -> Result<Vec<String>> {
        let n = self.read_sequence_len(4, bound)?;
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(self.read_string_bounded(string_bound)?);
        }
        Ok(v)
    }

    /// Reads a fixed array of primitives (`T[N]`, no count on the wire).
    #[inline]
    pub fn read_array<T: Primitive + Default, const N: usize>(&mut self) -> Result<[T; N]> {
        let mut a = [T::default(); N];
        if N == 0 {
            return Ok(a);
        }
        self.align(T::SIZE)?;
        let s = self.take(T::SIZE * N)?;
        for (x, c) in a.iter_mut().zip(s.chunks_exact(T::SIZE)) {
            *x = T::from_wire(c, self.endian);
        }
        Ok(a)
    }

    /// Reads `len` raw bytes aligned to `align`; nothing (and no alignment) when `len` is 0,
    /// as for the elements of an empty sequence.
    #[inline]
    pub fn read_block(&mut self, align: usize, len: usize) -> Result<&'a [u8]> {
        if len == 0 {
            return Ok(&[]);
        }
        self.align(align)?;
        self.take(len)
    }

    /// Reads `n` primitives after a count that [`Self::read_sequence_len`] has checked.
    #[inline]
    fn read_elements<T: Primitive>(&mut self, n: usize) -> Result<Vec<T>> {
        if n == 0 {
            return Ok(Vec::new());
        }
        self.align(T::SIZE)?;
        let s = self.take(T::SIZE * n)?;
        let endian = self.endian;
        Ok(s.chunks_exact(T::SIZE)
            .map(|c| T::from_wire(c, endian))
            .collect())
    }
}

/// Writes CDR values into a growing buffer, header first.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
    endian: Endian,
}

impl CdrWriter {
    /// A writer that starts with the encapsulation header (options zero).
    pub fn new(endian: Endian) -> Self {
        Self::with_buffer(Vec::new(), endian)
    }

    /// Like [`Self::new`], reusing `buf` (cleared first) to avoid an allocation.
    pub fn with_buffer(mut buf: Vec<u8>, endian: Endian) -> Self {
        buf.clear();
        buf.extend_from_slice(&endian.representation_id());
        buf.extend_from_slice(&[0, 0]);
        Self { buf, endian }
    }

    /// Byte order being written.
    pub fn endian(&self) -> Endian {
        self.endian
    }

    /// The encoded bytes, header included.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    /// Writes zero padding so the payload position is a multiple of `n` (a power of two).
    #[inline(always)]
    pub fn align(&mut self, n: usize) {
        let pos = self.buf.len() - HEADER_LEN;
        let pad = pos.wrapping_neg() & (n - 1);
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes one aligned primitive.
    #[inline(always)]
    pub fn write<T: Primitive>(&mut self, v: T) {
        self.align(T::SIZE);
        v.to_wire(self.endian, &mut self.buf);
    }

    /// Writes a `bool` as one byte.
    #[inline]
    pub fn write_bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Writes a string: length with NUL, bytes, NUL.
    pub fn write_string(&mut self, s: &str) {
        self.write_len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes a sequence count.
    #[inline]
    pub fn write_len(&mut self, n: usize) {
        // A length past u32 cannot be represented in CDR; saturate rather than wrap.
        self.write::<u32>(u32::try_from(n).unwrap_or(u32::MAX));
    }

    /// Writes a sequence of primitives: count, then elements.
    pub fn write_sequence<T: Primitive>(&mut self, v: &[T]) {
        self.write_len(v.len());
        self.write_elements(v);
    }

    /// Writes a sequence of `bool`.
    pub fn write_bool_sequence(&mut self, v: &[bool]) {
        self.write_len(v.len());
        self.buf.extend(v.iter().map(|&b| u8::from(b)));
    }

    /// Writes a sequence of strings.
    pub fn write_string_sequence(&mut self, v: &[String]) {
        self.write_len(v.len());
        for s in v {
            self.write_string(s);
        }
    }

    /// Writes primitives with no count (a fixed array, or sequence elements).
    #[inline]
    pub fn write_elements<T: Primitive>(&mut self, v: &[T]) {
        if v.is_empty() {
            return;
        }
        self.align(T::SIZE);
        self.buf.reserve(v.len() * T::SIZE);
        for &x in v {
            x.to_wire(self.endian, &mut self.buf);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(bytes: &[u8]) -> CdrReader<'_> {
        CdrReader::new(bytes, &Limits::default()).unwrap()
    }

    #[test]
    fn header_selects_endianness_and_rejects_others() {
        assert_eq!(reader(&[0, 1, 0, 0]).endian(), Endian::Little);
        assert_eq!(reader(&[0, 0, 9, 9]).endian(), Endian::Big);
        for id in 6u8..=0x0b {
            assert_eq!(
                CdrReader::new(&[0, id, 0, 0], &Limits::default()).unwrap_err(),
                CdrError::Xcdr2Unsupported { id: id.into() }
            );
        }
        assert_eq!(
            CdrReader::new(&[0, 3, 0, 0], &Limits::default()).unwrap_err(),
            CdrError::BadEncapsulation { id: 3 }
        );
        assert!(matches!(
            CdrReader::new(&[0, 1], &Limits::default()),
            Err(CdrError::Truncated { needed: 4, .. })
        ));
    }

    #[test]
    fn alignment_is_relative_to_payload() {
        let mut w = CdrWriter::new(Endian::Little);
        w.write(1u8);
        w.write(2u64);
        w.write(3u16);
        w.write(4u32);
        let b = w.finish();
        assert_eq!(
            b,
            [0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 3, 0, 0, 0, 4, 0, 0, 0]
        );
        let mut r = reader(&b);
        assert_eq!(r.read::<u8>().unwrap(), 1);
        assert_eq!(r.read::<u64>().unwrap(), 2);
        assert_eq!(r.read::<u16>().unwrap(), 3);
        assert_eq!(r.read::<u32>().unwrap(), 4);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn strings() {
        let mut w = CdrWriter::new(Endian::Big);
        w.write_string("");
        w.write_string("ab");
        let b = w.finish();
        assert_eq!(
            b,
            [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 3, b'a', b'b', 0]
        );
        let mut r = reader(&b);
        assert_eq!(r.read_string().unwrap(), "");
        assert_eq!(r.read_string().unwrap(), "ab");
        // Length 0 is tolerated as empty.
        assert_eq!(reader(&[0, 1, 0, 0, 0, 0, 0, 0]).read_string().unwrap(), "");
        // No NUL.
        assert_eq!(
            reader(&[0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b']).read_string(),
            Err(CdrError::MissingNul { at: 8 })
        );
        // Bad UTF-8.
        assert_eq!(
            reader(&[0, 1, 0, 0, 2, 0, 0, 0, 0xff, 0]).read_string(),
            Err(CdrError::InvalidUtf8 { at: 8 })
        );
        // Bounded.
        assert_eq!(
            reader(&[0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0]).read_string_bounded(1),
            Err(CdrError::BoundExceeded { len: 2, bound: 1 })
        );
    }

    #[test]
    fn huge_lengths_are_rejected_before_allocating() {
        let b = [0, 1, 0, 0, 0x00, 0xca, 0x9a, 0x3b]; // 1_000_000_000
        assert_eq!(
            reader(&b).read_sequence::<u16>(u32::MAX),
            Err(CdrError::SequenceTooLong {
                len: 1_000_000_000,
                limit: 1 << 20
            })
        );
        assert_eq!(
            reader(&b).read_string(),
            Err(CdrError::StringTooLong {
                len: 999_999_999,
                limit: 1 << 20
            })
        );
        let big = Limits {
            max_sequence_len: u32::MAX,
            max_string_len: u32::MAX,
        };
        let mut r = CdrReader::new(&b, &big).unwrap();
        assert!(matches!(
            r.read_sequence_len(6, u32::MAX),
            Err(CdrError::Truncated { .. })
        ));
        let mut r = CdrReader::new(&b, &big).unwrap();
        assert!(matches!(r.read_string(), Err(CdrError::Truncated { .. })));
    }

    #[test]
    fn primitive_sequences_and_arrays() {
        for endian in [Endian::Little, Endian::Big] {
            let mut w = CdrWriter::new(endian);
            w.write(7u8);
            w.write_sequence(&[1.5f64, -2.0]);
            w.write_elements(&[1i16, 2, 3]);
            w.write_bool_sequence(&[true, false]);
            let b = w.finish();
            let mut r = reader(&b);
            assert_eq!(r.read::<u8>().unwrap(), 7);
            assert_eq!(r.read_sequence::<f64>(2).unwrap(), [1.5, -2.0]);
            assert_eq!(r.read_array::<i16, 3>().unwrap(), [1, 2, 3]);
            assert_eq!(r.read_bool_sequence(u32::MAX).unwrap(), [true, false]);
        }
    }

    #[test]
    fn bools_must_be_zero_or_one() {
        assert_eq!(
            reader(&[0, 1, 0, 0, 2]).read_bool(),
            Err(CdrError::InvalidBool { value: 2, at: 4 })
        );
    }
}
