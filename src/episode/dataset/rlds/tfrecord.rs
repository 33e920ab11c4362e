//! TFRecord framing (tensorflow/core/lib/io/record_writer.cc): each record is its length as a
//! little-endian u64, the masked CRC-32C of those 8 bytes, the data, and the masked CRC-32C of
//! the data. No compression (TFDS writes its shards uncompressed).

use super::crc32c::masked_crc32c;
use std::io::Write;

/// The framing bytes around each record (length, its CRC, the data's CRC).
pub const FRAMING_BYTES: usize = 16;

/// Writes one record.
pub fn write_record(out: &mut impl Write, data: &[u8]) -> std::io::Result<()> {
    let length = (data.len() as u64).to_le_bytes();
    out.write_all(&length)?;
    out.write_all(&masked_crc32c(&length).to_le_bytes())?;
    out.write_all(data)?;
    out.write_all(&masked_crc32c(data).to_le_bytes())
}

/// The records of a TFRecord file's bytes, every CRC checked; an error says at which byte
/// offset the file is damaged.
pub fn read_records(bytes: &[u8]) -> Result<Vec<&[u8]>, String> {
    let mut records = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let header = bytes
            .get(at..at + 12)
            .ok_or_else(|| format!("truncated record header at byte {at}"))?;
        let length_bytes = &header[..8];
        let crc = u32::from_le_bytes(header[8..12].try_into().expect("4 bytes"));
        if crc != masked_crc32c(length_bytes) {
            return Err(format!("bad length CRC at byte {at}"));
        }
        let length = u64::from_le_bytes(length_bytes.try_into().expect("8 bytes"));
        let start = at + 12;
        let end = usize::try_from(length)
            .ok()
            .and_then(|n| start.checked_add(n))
            .filter(|&end| end + 4 <= bytes.len())
            .ok_or_else(|| format!("record at byte {at} claims {length} bytes past the end"))?;
        let data = &bytes[start..end];
        let crc = u32::from_le_bytes(bytes[end..end + 4].try_into().expect("4 bytes"));
        if crc != masked_crc32c(data) {
            return Err(format!("bad data CRC of the record at byte {at}"));
        }
        records.push(data);
        at = end + 4;
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_damage_is_found() {
        let mut file = Vec::new();
        for data in [&b"first"[..], b"", b"third record"] {
            write_record(&mut file, data).unwrap();
        }
        assert_eq!(file.len(), 3 * FRAMING_BYTES + 5 + 12);
        let records = read_records(&file).unwrap();
        assert_eq!(records, [&b"first"[..], b"", b"third record"]);
        // Framing of "first": length 5, then the masked CRCs.
        assert_eq!(&file[..8], &5u64.to_le_bytes());
        assert_eq!(
            &file[8..12],
            &masked_crc32c(&5u64.to_le_bytes()).to_le_bytes()
        );
        assert_eq!(&file[17..21], &masked_crc32c(b"first").to_le_bytes());

        let mut damaged = file.clone();
        damaged[13] ^= 1;
        assert_eq!(
            read_records(&damaged).unwrap_err(),
            "bad data CRC of the record at byte 0"
        );
        damaged = file.clone();
        damaged[0] ^= 1;
        assert_eq!(
            read_records(&damaged).unwrap_err(),
            "bad length CRC at byte 0"
        );
        assert!(read_records(&file[..file.len() - 1]).is_err());
    }
}
