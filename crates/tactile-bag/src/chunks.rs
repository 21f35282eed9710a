//! Reading a one-file MCAP bag chunk by chunk, for [`crate::ReadAhead`]: each chunk is read,
//! decompressed and indexed into a buffer of its own, and the consumer takes the messages
//! from there in place, so no message is copied out of its chunk.
//!
//! The order and the errors are those of [`crate::Bag::messages`], which reads the file through
//! mcap's `IndexedReader`:
//! - chunks in the order of their first log time (then of their place in the file);
//! - a chunk's messages by log time (then place);
//! - the messages of chunks whose times overlap merged by log time. That merge is the
//!   consumer's ([`crate::ReadAhead::next_message`]). It loads the next chunk before
//!   handing out a message logged after that chunk's first log time, as `IndexedReader` does.
//! - The same checks in the same order, with the same errors: chunk sizes against the record
//!   limit, a chunk past the end of the file, the decompressed size, record lengths, message
//!   headers, unknown channels.

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use mcap::records::{op, ChunkIndex, Record};
use mcap::{McapError, McapResult};
use zstd::zstd_safe::{get_error_name, DCtx, InBuffer, OutBuffer, ResetDirective, SafeResult};

use crate::error::{BagError, Result};
use crate::mcap_file::{limit_usize, mcap_err, open_file, read_at};
use crate::read_ahead::{Batch, Item, Slot, Then};
use crate::reader::ReadOptions;

/// Length of a record's opcode and length fields.
const RECORD_HEAD: usize = 1 + 8;

/// Largest chunk (compressed or not) read this way. About eight chunk buffers are in flight
/// (per reading thread two in the channel and one being filled, and the consumer's), so
/// this bounds them to about 128 MiB; a file whose chunks declare more goes to the plain
/// reader, which holds fewer. (Where chunks overlap in time, the consumer holds every chunk
/// of the overlap, as the plain reader does.) The mcap writers' default chunk is 768 KiB.
const MAX_CHUNK_LEN: u64 = 16 << 20;

/// mcap's `check_len`: a length as `usize`, if it is within `limit`.
fn check_len(len: u64, limit: usize) -> Option<usize> {
    usize::try_from(len).ok().filter(|&l| l <= limit)
}

/// The chunks of one MCAP file, read one at a time into [`Batch`]es. Each reading thread has
/// its own (its own file handle and zstd context).
pub(crate) struct ChunkSource {
    path: PathBuf,
    file: File,
    file_size: u64,
    /// In the order they are read.
    chunks: Vec<ChunkIndex>,
    topics: HashMap<u16, usize>,
    /// Per topic index, whether its messages are handed out (`None`: all are).
    keep: Option<Vec<bool>>,
    limit: usize,
    zstd: Option<DCtx<'static>>,
    compressed: Vec<u8>,
}

impl ChunkSource {
    /// Whether the file's chunks can be read here: each is zstd-compressed or stored as is,
    /// and at most [`MAX_CHUNK_LEN`] long either way. (An lz4 chunk, an unknown compression
    /// or a larger chunk is left to the plain reader.)
    pub(crate) fn suits(summary: &mcap::Summary) -> bool {
        summary.chunk_indexes.iter().all(|c| {
            (c.compression.is_empty() || c.compression == "zstd")
                && c.compressed_size <= MAX_CHUNK_LEN
                && c.uncompressed_size <= MAX_CHUNK_LEN
        })
    }

    /// Opens the file and checks its chunk indexes as `IndexedReader::new_with_options` does.
    pub(crate) fn open(
        path: &Path,
        summary: &mcap::Summary,
        topics: HashMap<u16, usize>,
        keep: Option<Vec<bool>>,
        opts: &ReadOptions,
    ) -> Result<ChunkSource> {
        let file = open_file(path)?;
        let file_size = file.metadata().map_err(|e| BagError::io(path, e))?.len();
        let limit = limit_usize(opts);
        let mut chunks = summary.chunk_indexes.clone();
        for c in &chunks {
            c.compressed_data_offset().map_err(|e| mcap_err(path, e))?;
        }
        chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        for c in &chunks {
            if check_len(c.compressed_size, limit).is_none()
                || check_len(c.uncompressed_size, limit).is_none()
            {
                return Err(mcap_err(path, McapError::ChunkTooLarge(c.compressed_size)));
            }
        }
        Ok(ChunkSource {
            path: path.to_path_buf(),
            file,
            file_size,
            chunks,
            topics,
            keep,
            limit,
            zstd: None,
            compressed: Vec::new(),
        })
    }

    /// How many chunks the file has.
    pub(crate) fn len(&self) -> usize {
        self.chunks.len()
    }

    /// Reads chunk `k` (in reading order) into `batch`, replacing what it held: its
    /// decompressed data in `batch.data` (grown, never shrunk) and an item per message record
    /// in log-time order. `batch.then` says what follows. Past the last chunk the batch is
    /// empty and nothing follows.
    pub(crate) fn fill(&mut self, k: usize, batch: &mut Batch) -> Result<()> {
        batch.items.clear();
        batch.next = 0;
        batch.then = match self.chunks.get(k + 1) {
            Some(c) => Then::Chunk {
                start_ns: c.message_start_time,
            },
            None => Then::End,
        };
        let Some(index) = self.chunks.get(k) else {
            batch.then = Then::End;
            return Ok(());
        };
        let path = &self.path;
        let offset = index
            .compressed_data_offset()
            .map_err(|e| mcap_err(path, e))?;
        let length = check_len(index.compressed_size, self.limit)
            .ok_or_else(|| mcap_err(path, McapError::ChunkTooLarge(index.compressed_size)))?;
        let size = check_len(index.uncompressed_size, self.limit)
            .ok_or_else(|| mcap_err(path, McapError::ChunkTooLarge(index.compressed_size)))?;
        let src = read_at(
            path,
            &mut self.file,
            self.file_size,
            offset,
            length,
            &mut self.compressed,
        )?;
        if batch.data.len() < size {
            batch.data.resize(size, 0);
        }
        let dst = &mut batch.data[..size];
        decompress(&mut self.zstd, &index.compression, src, dst).map_err(|e| mcap_err(path, e))?;
        index_messages(
            dst,
            self.limit,
            &self.topics,
            self.keep.as_deref(),
            &mut batch.items,
        )
        .map_err(|e| mcap_err(path, e))?;
        batch.data_start = offset;
        Ok(())
    }
}

fn zstd_result(res: SafeResult) -> McapResult<usize> {
    res.map_err(|code| McapError::DecompressionError(get_error_name(code).into()))
}

/// Decompresses one chunk's data into `dst`, which is exactly the chunk's uncompressed size,
/// as mcap's `Decompressors::decompress_chunk` does with its zstd decoder (one streaming
/// context, reset after each chunk), with the same errors.
fn decompress(
    zstd: &mut Option<DCtx<'static>>,
    compression: &str,
    src: &[u8],
    dst: &mut [u8],
) -> McapResult<()> {
    if compression.is_empty() {
        if src.len() != dst.len() {
            return Err(McapError::DecompressionError(format!(
                "uncompressed chunk size mismatch: expected {}, got {}",
                dst.len(),
                src.len()
            )));
        }
        dst.copy_from_slice(src);
        return Ok(());
    }
    if compression != "zstd" {
        return Err(McapError::UnsupportedCompression(compression.into()));
    }
    let ctx = match zstd {
        Some(ctx) => ctx,
        None => {
            let mut ctx = DCtx::create();
            zstd_result(ctx.init())?;
            zstd.insert(ctx)
        }
    };
    let mut input_pos = 0;
    let mut output_pos = 0;
    let mut decompressed = Ok(());
    while output_pos < dst.len() {
        let mut input = InBuffer::around(&src[input_pos..]);
        let mut output = OutBuffer::around(&mut dst[output_pos..]);
        if let Err(e) = zstd_result(ctx.decompress_stream(&mut output, &mut input)) {
            decompressed = Err(e);
            break;
        }
        if input.pos == 0 && output.pos() == 0 {
            decompressed = Err(McapError::DecompressionError(
                "decompressor made no progress".into(),
            ));
            break;
        }
        input_pos += input.pos;
        output_pos += output.pos();
    }
    let reset = zstd_result(ctx.reset(ResetDirective::SessionOnly)).map(|_| ());
    decompressed.and(reset)
}

/// Indexes the records of one decompressed chunk as mcap's `index_messages` does: an item
/// per message record, then sorted by (log time, place) if they were not in that order.
fn index_messages(
    chunk: &[u8],
    limit: usize,
    topics: &HashMap<u16, usize>,
    keep: Option<&[bool]>,
    items: &mut Vec<Item>,
) -> McapResult<()> {
    let mut offset = 0usize;
    let mut sorted = true;
    let mut latest = 0u64;
    while offset < chunk.len() {
        let buf = &chunk[offset..];
        let Some((&[opcode], buf)) = buf.split_first_chunk() else {
            return Err(McapError::UnexpectedEoc);
        };
        let Some((&len_buf, buf)) = buf.split_first_chunk() else {
            return Err(McapError::UnexpectedEoc);
        };
        let len = u64::from_le_bytes(len_buf);
        let len = check_len(len, limit).ok_or(McapError::RecordTooLarge { opcode, len })?;
        let Some(record) = buf.get(..len) else {
            return Err(McapError::UnexpectedEoc);
        };
        let body = offset + RECORD_HEAD;
        let next_offset = body + len;
        if opcode == op::MESSAGE {
            let Record::Message { header, data } = mcap::parse_record(op::MESSAGE, record)? else {
                return Err(McapError::UnexpectedEoc);
            };
            let slot = match topics.get(&header.channel_id) {
                None => Slot::Unknown(header.channel_id),
                Some(&t) if keep.is_none_or(|k| k.get(t).copied().unwrap_or(false)) => {
                    Slot::Kept(t)
                }
                Some(_) => Slot::Skipped,
            };
            sorted &= header.log_time >= latest;
            latest = latest.max(header.log_time);
            items.push(Item {
                slot,
                log_time_ns: header.log_time,
                publish_time_ns: header.publish_time,
                offset,
                start: next_offset - data.len(),
                end: next_offset,
            });
        }
        offset = next_offset;
    }
    if !sorted {
        items.sort_unstable_by_key(|i| (i.log_time_ns, i.offset));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(compression: &str, compressed: u64, uncompressed: u64) -> ChunkIndex {
        ChunkIndex {
            message_start_time: 0,
            message_end_time: 0,
            chunk_start_offset: 0,
            chunk_length: 0,
            message_index_offsets: Default::default(),
            message_index_length: 0,
            compression: compression.into(),
            compressed_size: compressed,
            uncompressed_size: uncompressed,
        }
    }

    fn summary(chunks: Vec<ChunkIndex>) -> mcap::Summary {
        mcap::Summary {
            chunk_indexes: chunks,
            ..Default::default()
        }
    }

    #[test]
    fn only_zstd_and_stored_chunks_of_bounded_size_are_read_here() {
        let ok = chunk("zstd", 1 << 20, 4 << 20);
        assert!(ChunkSource::suits(&summary(vec![])));
        assert!(ChunkSource::suits(&summary(vec![
            ok.clone(),
            chunk("", 5, 5)
        ])));
        assert!(ChunkSource::suits(&summary(vec![chunk(
            "zstd",
            MAX_CHUNK_LEN,
            MAX_CHUNK_LEN
        )])));
        for bad in [
            chunk("lz4", 10, 10),
            chunk("brotli", 10, 10),
            chunk("zstd", 10, MAX_CHUNK_LEN + 1),
            chunk("", MAX_CHUNK_LEN + 1, MAX_CHUNK_LEN + 1),
            chunk("zstd", u64::MAX, 10),
        ] {
            assert!(
                !ChunkSource::suits(&summary(vec![ok.clone(), bad.clone()])),
                "{bad:?}"
            );
        }
    }
}
