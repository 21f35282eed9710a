//! One rosbag2 sqlite3 (`.db3`) file: its topics and a paged stream of its messages in
//! timestamp order. Every schema rosbag2 has written is read: `topics` without
//! `offered_qos_profiles` (Dashing), without `type_description_hash` (before Iron), with or
//! without the `schema`, `metadata` and `message_definitions` tables.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags, OptionalExtension};

use crate::error::{BagError, Result};
use crate::reader::ReadOptions;
use crate::Message;

/// Rows fetched per query.
const BATCH_ROWS: i64 = 512;
/// A batch stops early once it holds this much message data.
const BATCH_BYTES: u64 = 16 << 20;

/// One row of the `topics` table, with its definition where the file has one.
#[derive(Debug, Clone)]
pub(crate) struct SqliteTopic {
    pub id: i64,
    pub name: String,
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: String,
    pub type_description_hash: String,
    pub message_definition: Option<String>,
}

/// What [`scan`] learnt about one file.
pub(crate) struct SqliteScan {
    pub topics: Vec<SqliteTopic>,
    /// Messages per topic id (only when asked for).
    pub counts: Option<BTreeMap<i64, u64>>,
    pub time_range: Option<(u64, u64)>,
    pub ros_distro: Option<String>,
}

fn sql_err(path: &Path, source: rusqlite::Error) -> BagError {
    BagError::Sqlite {
        file: path.to_path_buf(),
        source,
    }
}

/// Opens read-only and `immutable` (no locks, no journal files: the bag may sit in a
/// read-only folder, and is not being written while read).
fn connect(path: &Path) -> Result<Connection> {
    if !path.is_file() {
        return Err(BagError::NotFound {
            path: path.to_path_buf(),
        });
    }
    let Some(text) = path.to_str() else {
        return Err(BagError::corrupt(path, "path is not valid UTF-8"));
    };
    let mut uri = String::from("file:");
    for c in text.chars() {
        match c {
            '%' => uri.push_str("%25"),
            '?' => uri.push_str("%3f"),
            '#' => uri.push_str("%23"),
            c => uri.push(c),
        }
    }
    uri.push_str("?immutable=1");
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY
        | OpenFlags::SQLITE_OPEN_URI
        | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    Connection::open_with_flags(&uri, flags).map_err(|e| sql_err(path, e))
}

fn has_table(conn: &Connection, name: &str) -> rusqlite::Result<bool> {
    conn.query_row(
        "SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = ?1",
        [name],
        |r| r.get::<_, i64>(0),
    )
    .map(|n| n > 0)
}

fn columns(conn: &Connection, table: &str) -> rusqlite::Result<Vec<String>> {
    let mut stmt = conn.prepare(&format!("PRAGMA table_info({table})"))?;
    let cols = stmt
        .query_map([], |r| r.get::<_, String>(1))?
        .collect::<rusqlite::Result<Vec<_>>>()?;
    Ok(cols)
}

fn to_u64(path: &Path, t: i64) -> Result<u64> {
    u64::try_from(t).map_err(|_| BagError::corrupt(path, format!("negative timestamp {t}")))
}

/// Learns what is in one `.db3`. `count`: also count messages per topic (a scan of the
/// `messages` table).
pub(crate) fn scan(path: &Path, count: bool) -> Result<SqliteScan> {
    let conn = connect(path)?;
    let e = |err| sql_err(path, err);
    if !has_table(&conn, "topics").map_err(e)? || !has_table(&conn, "messages").map_err(e)? {
        return Err(BagError::corrupt(
            path,
            "not a rosbag2 sqlite3 file: no `topics` or `messages` table",
        ));
    }
    let cols = columns(&conn, "topics").map_err(e)?;
    let col = |name: &str| {
        if cols.iter().any(|c| c == name) {
            name.to_string()
        } else {
            "''".to_string()
        }
    };
    let sql = format!(
        "SELECT id, name, type, serialization_format, {}, {} FROM topics ORDER BY id",
        col("offered_qos_profiles"),
        col("type_description_hash")
    );
    let mut topics = {
        let mut stmt = conn.prepare(&sql).map_err(e)?;
        let rows = stmt
            .query_map([], |r| {
                Ok(SqliteTopic {
                    id: r.get(0)?,
                    name: r.get(1)?,
                    type_name: r.get(2)?,
                    serialization_format: r.get(3)?,
                    offered_qos_profiles: r.get(4)?,
                    type_description_hash: r.get(5)?,
                    message_definition: None,
                })
            })
            .map_err(e)?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(e)?
    };

    if has_table(&conn, "message_definitions").map_err(e)? {
        let mut defs: HashMap<String, String> = HashMap::new();
        let mut stmt = conn
            .prepare("SELECT topic_type, encoded_message_definition FROM message_definitions ORDER BY id")
            .map_err(e)?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))
            .map_err(e)?;
        for row in rows {
            let (ty, def) = row.map_err(e)?;
            if !def.is_empty() {
                defs.entry(ty).or_insert(def);
            }
        }
        for t in &mut topics {
            t.message_definition = defs.get(&t.type_name).cloned();
        }
    }

    let ros_distro = if has_table(&conn, "schema").map_err(e)? {
        conn.query_row(
            "SELECT ros_distro FROM schema ORDER BY schema_version DESC LIMIT 1",
            [],
            |r| r.get::<_, String>(0),
        )
        .optional()
        .map_err(e)?
    } else {
        None
    };

    let (min, max): (Option<i64>, Option<i64>) = conn
        .query_row(
            "SELECT MIN(timestamp), MAX(timestamp) FROM messages",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .map_err(e)?;
    let time_range = match (min, max) {
        (Some(a), Some(b)) => Some((to_u64(path, a)?, to_u64(path, b)?)),
        _ => None,
    };

    let counts = if count {
        let mut stmt = conn
            .prepare("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id")
            .map_err(e)?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))
            .map_err(e)?;
        let mut counts = BTreeMap::new();
        for row in rows {
            let (id, n) = row.map_err(e)?;
            counts.insert(id, u64::try_from(n).unwrap_or(0));
        }
        Some(counts)
    } else {
        None
    };

    Ok(SqliteScan {
        topics,
        counts,
        time_range,
        ros_distro,
    })
}

/// Messages of one `.db3` by (timestamp, id), fetched in bounded batches (keyset paging, so
/// no statement outlives a call and memory stays bounded).
pub(crate) struct SqliteStream {
    path: PathBuf,
    conn: Connection,
    topics: HashMap<i64, usize>,
    batch: VecDeque<Message>,
    last: (i64, i64),
    done: bool,
    limit: u64,
}

impl SqliteStream {
    /// `topics` maps `topics.id` to topic indexes of the bag.
    pub(crate) fn open(
        path: &Path,
        topics: HashMap<i64, usize>,
        opts: &ReadOptions,
    ) -> Result<Self> {
        Ok(SqliteStream {
            path: path.to_path_buf(),
            conn: connect(path)?,
            topics,
            batch: VecDeque::new(),
            last: (i64::MIN, i64::MIN),
            done: false,
            limit: opts.max_record_len,
        })
    }

    fn fill(&mut self) -> Result<()> {
        let path = &self.path;
        let e = |err| sql_err(path, err);
        let mut stmt = self
            .conn
            .prepare_cached(
                "SELECT id, topic_id, timestamp, length(data), data FROM messages \
                 WHERE timestamp >= ?1 AND (timestamp > ?1 OR id > ?2) \
                 ORDER BY timestamp, id LIMIT ?3",
            )
            .map_err(e)?;
        let mut rows = stmt
            .query(rusqlite::params![self.last.0, self.last.1, BATCH_ROWS])
            .map_err(e)?;
        let mut n = 0;
        let mut bytes = 0u64;
        while let Some(row) = rows.next().map_err(e)? {
            let id: i64 = row.get(0).map_err(e)?;
            let topic_id: i64 = row.get(1).map_err(e)?;
            let ts: i64 = row.get(2).map_err(e)?;
            let len: Option<i64> = row.get(3).map_err(e)?;
            let len = u64::try_from(len.unwrap_or(0)).unwrap_or(0);
            if len > self.limit {
                return Err(BagError::RecordTooLarge {
                    file: path.clone(),
                    len,
                    limit: self.limit,
                });
            }
            let Some(&topic) = self.topics.get(&topic_id) else {
                return Err(BagError::corrupt(
                    path,
                    format!("message {id} on unknown topic id {topic_id}"),
                ));
            };
            let t = to_u64(path, ts)?;
            // Fetched only after the length check.
            let data: Option<Vec<u8>> = row.get(4).map_err(e)?;
            self.last = (ts, id);
            n += 1;
            bytes += len;
            self.batch.push_back(Message {
                topic,
                log_time_ns: t,
                publish_time_ns: t,
                data: data.unwrap_or_default(),
            });
            if bytes >= BATCH_BYTES {
                return Ok(());
            }
        }
        if n < BATCH_ROWS {
            self.done = true;
        }
        Ok(())
    }

    pub(crate) fn next_message(&mut self) -> Result<Option<Message>> {
        if self.batch.is_empty() && !self.done {
            self.fill()?;
        }
        Ok(self.batch.pop_front())
    }
}
