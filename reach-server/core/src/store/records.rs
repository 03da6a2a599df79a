//! The record layout both stores share (see the [module docs](super)): framing with magic,
//! version and checksum, path and graph records, and the keys of path records. Public so that
//! every [`Store`](super::Store) implementation writes the very same bytes.

use serde::{Deserialize, Serialize};

use super::{PathKey, StoreError, StoredPath};

/// Version of the stored-entry encoding; bump when the layout changes.
pub const FORMAT_VERSION: u32 = 1;

/// Magic bytes of a path record.
pub const PATH_MAGIC: [u8; 4] = *b"RLPT";
/// Magic bytes of a graph record.
pub const GRAPH_MAGIC: [u8; 4] = *b"RLGR";
/// Bytes of the blake3 checksum kept at the end of every record.
pub const CHECKSUM_LEN: usize = 16;
/// Bytes of magic + version at the start of every record.
pub const HEADER_LEN: usize = 8;
/// Length of [`PathKey::to_bytes`].
pub const KEY_LEN: usize = 48;
/// Separator between the signature and the key bytes in a path's key.
pub const SEPARATOR: u8 = b'/';

/// The payload of a graph record: the signature travels inside the record. (postcard writes a
/// byte sequence as its length plus the raw bytes, so no `serde_bytes` is needed.)
#[derive(Serialize)]
struct GraphRecord<'a> {
    /// Workspace signature the graph was built for.
    signature: &'a str,
    /// The encoded graph snapshot.
    bytes: &'a [u8],
}

/// Owned form of [`GraphRecord`], for decoding.
#[derive(Deserialize)]
struct GraphRecordOwned {
    /// Workspace signature the graph was built for.
    signature: String,
    /// The encoded graph snapshot.
    bytes: Vec<u8>,
}

/// First [`CHECKSUM_LEN`] bytes of the blake3 hash of `data`.
pub fn checksum(data: &[u8]) -> [u8; CHECKSUM_LEN] {
    let hash = blake3::hash(data);
    let mut out = [0_u8; CHECKSUM_LEN];
    out.copy_from_slice(&hash.as_bytes()[..CHECKSUM_LEN]);
    out
}

/// Frames `payload` as `magic + version (u32 LE) + payload + checksum`.
pub fn frame(magic: [u8; 4], version: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + CHECKSUM_LEN);
    out.extend_from_slice(&magic);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(payload);
    let sum = checksum(&out);
    out.extend_from_slice(&sum);
    out
}

/// Checks length, magic and checksum of a framed record. Returns the version and the payload,
/// or a description of what failed (for [`StoreError::Corrupt`]).
pub fn unframe(magic: [u8; 4], record: &[u8]) -> Result<(u32, &[u8]), String> {
    if record.len() < HEADER_LEN + CHECKSUM_LEN {
        return Err(format!(
            "record is {} bytes, shorter than the {} bytes of header and checksum",
            record.len(),
            HEADER_LEN + CHECKSUM_LEN
        ));
    }
    if record[..4] != magic {
        return Err(format!(
            "magic bytes are {}, expected {} ({:?})",
            hex::encode(&record[..4]),
            hex::encode(magic),
            String::from_utf8_lossy(&magic)
        ));
    }
    let (body, sum) = record.split_at(record.len() - CHECKSUM_LEN);
    if checksum(body) != sum {
        return Err(format!(
            "checksum mismatch (stored {}, computed {})",
            hex::encode(sum),
            hex::encode(checksum(body))
        ));
    }
    let mut version = [0_u8; 4];
    version.copy_from_slice(&body[4..HEADER_LEN]);
    Ok((u32::from_le_bytes(version), &body[HEADER_LEN..]))
}

/// Name of a path record, for errors.
pub fn path_what(signature: &str, key: &PathKey) -> String {
    format!("path record {signature}/{}", key.describe())
}

/// Name of a graph record, for errors.
pub fn graph_what(signature: &str) -> String {
    format!("graph record for workspace signature {signature}")
}

/// Encodes a path record.
pub fn encode_path(
    signature: &str,
    key: &PathKey,
    path: &StoredPath,
) -> Result<Vec<u8>, StoreError> {
    let payload = postcard::to_allocvec(path).map_err(|e| StoreError::Corrupt {
        what: path_what(signature, key),
        message: format!("cannot encode the path: {e}"),
    })?;
    Ok(frame(PATH_MAGIC, FORMAT_VERSION, &payload))
}

/// Decodes and verifies a path record.
pub fn decode_path(
    signature: &str,
    key: &PathKey,
    record: &[u8],
) -> Result<StoredPath, StoreError> {
    let corrupt = |message: String| StoreError::Corrupt {
        what: path_what(signature, key),
        message,
    };
    let (version, payload) = unframe(PATH_MAGIC, record).map_err(corrupt)?;
    if version != FORMAT_VERSION {
        return Err(corrupt(format!(
            "record has format version {version}, this build reads format version \
             {FORMAT_VERSION}"
        )));
    }
    let path: StoredPath = postcard::from_bytes(payload)
        .map_err(|e| corrupt(format!("payload does not decode: {e}")))?;
    if path.positions.len() != path.path.len() {
        return Err(corrupt(format!(
            "{} configurations but {} end-effector positions",
            path.path.len(),
            path.positions.len()
        )));
    }
    Ok(path)
}

/// Encodes a graph record (embedding the signature).
pub fn encode_graph(signature: &str, bytes: &[u8]) -> Result<Vec<u8>, StoreError> {
    encode_graph_version(signature, bytes, FORMAT_VERSION)
}

/// Encodes a graph record with an explicit format version (tests write other versions).
pub fn encode_graph_version(
    signature: &str,
    bytes: &[u8],
    version: u32,
) -> Result<Vec<u8>, StoreError> {
    let payload = postcard::to_allocvec(&GraphRecord { signature, bytes }).map_err(|e| {
        StoreError::Corrupt {
            what: graph_what(signature),
            message: format!("cannot encode the graph record: {e}"),
        }
    })?;
    Ok(frame(GRAPH_MAGIC, version, &payload))
}

/// Decodes and verifies a graph record stored under `signature`.
pub fn decode_graph(signature: &str, record: &[u8]) -> Result<Vec<u8>, StoreError> {
    let corrupt = |message: String| StoreError::Corrupt {
        what: graph_what(signature),
        message,
    };
    let (version, payload) = unframe(GRAPH_MAGIC, record).map_err(corrupt)?;
    if version != FORMAT_VERSION {
        return Err(StoreError::Mismatch {
            expected: format!("format version {FORMAT_VERSION}"),
            found: format!("format version {version} (graph record for {signature})"),
        });
    }
    let rec: GraphRecordOwned = postcard::from_bytes(payload)
        .map_err(|e| corrupt(format!("payload does not decode: {e}")))?;
    if rec.signature != signature {
        return Err(StoreError::Mismatch {
            expected: format!("workspace signature {signature}"),
            found: format!("workspace signature {}", rec.signature),
        });
    }
    Ok(rec.bytes)
}

/// Prefix of every path key of `signature`: the signature bytes and the separator.
pub fn path_prefix(signature: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(signature.len() + 1);
    out.extend_from_slice(signature.as_bytes());
    out.push(SEPARATOR);
    out
}

/// Full key of a path record: `signature + b'/' + key.to_bytes()`.
pub fn path_db_key(signature: &str, key: &PathKey) -> Vec<u8> {
    let mut out = path_prefix(signature);
    out.extend_from_slice(&key.to_bytes());
    out
}

/// Whether a full key found by a prefix scan of `prefix` really belongs to that signature (and
/// not to a longer signature that happens to start with it and the separator).
pub fn belongs(prefix: &[u8], full: &[u8]) -> bool {
    full.len() == prefix.len() + KEY_LEN && full.starts_with(prefix)
}

/// Decodes one `(full key, value)` pair of a prefix scan.
pub fn decode_entry(
    signature: &str,
    prefix: &[u8],
    full: &[u8],
    value: &[u8],
) -> Result<(PathKey, StoredPath), StoreError> {
    let raw = &full[prefix.len()..];
    let key = PathKey::from_bytes(raw).ok_or_else(|| StoreError::Corrupt {
        what: format!("path record {signature}/{}", hex::encode(raw)),
        message: "key bytes do not decode to a sorted pair of points".to_owned(),
    })?;
    Ok((key, decode_path(signature, &key, value)?))
}
