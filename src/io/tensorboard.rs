//! TensorBoard event files of a run's per-episode metrics (`ssac train --tensorboard`).
//!
//! No maintained Rust crate writes them (the known one is stale), and the format is small, so
//! it is written here: a file of records, each
//!
//! ```text
//! u64 length (little-endian) | u32 masked crc32c(length bytes) | data | u32 masked crc32c(data)
//! ```
//!
//! with `masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8`, and every record's data an `Event`
//! protobuf (`prost`; `crc32c` for the checksums). The first event names the file version,
//! each following one holds one scalar (`Summary.Value.simple_value`) at the step `env_steps`.
//!
//! The whole file is rewritten (atomically) from the metrics at every checkpoint: the rows are
//! deterministic, so a resumed run writes the same bytes, and TensorBoard, which re-reads a
//! file from its last offset, sees the new rows appear. Imports only `io`.

use std::path::{Path, PathBuf};

use anyhow::Result;
use prost::Message;

use super::write_atomic;

#[derive(Clone, PartialEq, Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
}

#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `Summary.Value`.
#[derive(Clone, PartialEq, Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// `crc32c` masked as TFRecord files store it (a CRC of data that contains CRCs is weak).
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let c = crc32c::crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// One record of the file: length, its masked CRC, the data, the data's masked CRC.
pub fn record(data: &[u8], out: &mut Vec<u8>) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

/// Splits a file into its records' data, checking both CRCs of each (None if it is damaged).
pub fn read_records(mut bytes: &[u8]) -> Option<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    while !bytes.is_empty() {
        let len_bytes: [u8; 8] = bytes.get(..8)?.try_into().ok()?;
        let crc = u32::from_le_bytes(bytes.get(8..12)?.try_into().ok()?);
        if crc != masked_crc32c(&len_bytes) {
            return None;
        }
        let n = usize::try_from(u64::from_le_bytes(len_bytes)).ok()?;
        let data = bytes.get(12..12usize.checked_add(n)?)?;
        let crc = u32::from_le_bytes(bytes.get(12 + n..16 + n)?.try_into().ok()?);
        if crc != masked_crc32c(data) {
            return None;
        }
        out.push(data.to_vec());
        bytes = &bytes[16 + n..];
    }
    Some(out)
}

/// The event file of a run directory: `events.out.tfevents.<start>.ssac`, `start` the run's
/// start (whole seconds since 1970), so `tensorboard --logdir runs/` lists each run by its
/// directory.
pub fn event_file(dir: &Path, start: f64) -> PathBuf {
    dir.join(format!("events.out.tfevents.{}.ssac", start.floor() as i64))
}

/// The events of a metrics table: one scalar per cell, tag `episode/<column>`, step from the
/// `step_column` (environment steps), wall time `start + <wall_column>`. Empty (NaN) cells and
/// the step and wall-time columns themselves are left out.
pub fn encode_metrics(
    columns: &[String],
    rows: &[Vec<f64>],
    step_column: &str,
    wall_column: &str,
    start: f64,
) -> Vec<u8> {
    let step_i = columns.iter().position(|c| c == step_column);
    let wall_i = columns.iter().position(|c| c == wall_column);
    let mut out = Vec::new();
    let version = Event {
        wall_time: start,
        step: 0,
        file_version: Some("brain.Event:2".into()),
        summary: None,
    };
    record(&version.encode_to_vec(), &mut out);
    for (k, row) in rows.iter().enumerate() {
        let step = step_i.map_or(k as i64, |i| row[i] as i64);
        let wall_time = start + wall_i.map_or(0.0, |i| row[i]);
        let value: Vec<SummaryValue> = columns
            .iter()
            .zip(row)
            .enumerate()
            .filter(|&(i, (_, v))| Some(i) != step_i && Some(i) != wall_i && v.is_finite())
            .map(|(_, (c, &v))| SummaryValue {
                tag: format!("episode/{c}"),
                simple_value: Some(v as f32),
            })
            .collect();
        let event = Event {
            wall_time,
            step,
            file_version: None,
            summary: Some(Summary { value }),
        };
        record(&event.encode_to_vec(), &mut out);
    }
    out
}

/// Writes (replaces) the run directory's event file.
pub fn write_metrics(
    dir: &Path,
    columns: &[String],
    rows: &[Vec<f64>],
    step_column: &str,
    wall_column: &str,
    start: f64,
) -> Result<()> {
    let bytes = encode_metrics(columns, rows, step_column, wall_column, start);
    write_atomic(&event_file(dir, start), &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_and_its_mask_match_known_values() {
        // The CRC-32C check value (RFC 3720, B.4): "123456789" -> 0xE3069283.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        // 32 zero bytes -> 0x8A9136AA (RFC 3720, B.4).
        assert_eq!(crc32c::crc32c(&[0u8; 32]), 0x8A91_36AA);
        // The mask by hand: ((c >> 15) | (c << 17)) + 0xa282ead8 for c = 0xE3069283.
        assert_eq!(masked_crc32c(b"123456789"), 0xC78A_B0E5);
    }

    #[test]
    fn a_record_is_length_crc_data_crc() {
        let mut out = Vec::new();
        record(b"abc", &mut out);
        assert_eq!(out.len(), 8 + 4 + 3 + 4);
        assert_eq!(&out[..8], &3u64.to_le_bytes());
        assert_eq!(
            &out[8..12],
            &masked_crc32c(&3u64.to_le_bytes()).to_le_bytes()
        );
        assert_eq!(&out[12..15], b"abc");
        assert_eq!(&out[15..], &masked_crc32c(b"abc").to_le_bytes());
        assert_eq!(read_records(&out), Some(vec![b"abc".to_vec()]));
        // A flipped bit anywhere is detected.
        for i in 0..out.len() {
            let mut bad = out.clone();
            bad[i] ^= 4;
            assert_eq!(read_records(&bad), None, "byte {i}");
        }
    }

    #[test]
    fn metrics_become_one_scalar_per_cell() {
        let columns: Vec<String> = ["env_steps", "episode_return", "q_loss", "wall_time_s"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let rows = vec![
            vec![50.0, 1.5, f64::NAN, 0.25],
            vec![100.0, 2.5, 0.125, 0.5],
        ];
        let bytes = encode_metrics(&columns, &rows, "env_steps", "wall_time_s", 1000.0);
        let records = read_records(&bytes).expect("valid records");
        assert_eq!(records.len(), 3);
        let first = Event::decode(records[0].as_slice()).expect("event");
        assert_eq!(first.file_version.as_deref(), Some("brain.Event:2"));
        let e = Event::decode(records[2].as_slice()).expect("event");
        assert_eq!((e.step, e.wall_time), (100, 1000.5));
        let values = e.summary.expect("summary").value;
        assert_eq!(values.len(), 2);
        assert_eq!(values[1].tag, "episode/q_loss");
        assert_eq!(values[1].simple_value, Some(0.125));
        // The NaN cell of the first row is left out.
        let e = Event::decode(records[1].as_slice()).expect("event");
        assert_eq!(e.summary.expect("summary").value.len(), 1);
    }
}
