//! Every page of a Parquet file checked against the file before Apache Arrow's reader reads
//! it. The reader allocates what a page header declares (a buffer of `compressed_page_size`
//! bytes to read the page into, `uncompressed_page_size` bytes to decompress it into), so a
//! 10 KB file whose page header declares 2³¹ bytes made it allocate 2 GB. Here each column
//! chunk must lie inside the file, each page inside its chunk, and no page may claim to
//! decompress to more than Snappy can produce from its bytes; a file that breaks one is
//! refused with the place, and nothing is allocated beyond the file's own size.
//!
//! The page headers are Thrift compact-protocol structs (the Parquet format's
//! `parquet.thrift`: `PageHeader` field 2 is `uncompressed_page_size`, field 3
//! `compressed_page_size`, both i32); the walk below reads those two and skips every other
//! field, nested structs included, without allocating.

use parquet::file::metadata::ParquetMetaDataReader;
use std::fs::File;
use std::os::unix::fs::FileExt;

/// Snappy's most expansive element is a 3-byte copy of 64 bytes (the format's description
/// in the snappy repository): no page decompresses to more than 22 times its bytes, plus a
/// little for the length preamble of tiny pages.
const SNAPPY_MAX_RATIO: u64 = 22;
const SMALL_PAGE_BYTES: u64 = 64 << 10;

/// How deep Thrift structs and containers may nest in a page header (the format nests 3).
const MAX_DEPTH: usize = 32;

/// Refuses a Parquet file whose column chunks or pages do not fit the file (the message says
/// where). A file whose footer does not parse passes: the reader reports that itself, and the
/// footer is bounded by the file's size.
pub(super) fn check_pages(file: &File) -> Result<(), String> {
    let file_bytes = file.metadata().map_err(|e| e.to_string())?.len();
    let Ok(metadata) = ParquetMetaDataReader::new().parse_and_finish(file) else {
        return Ok(());
    };
    for (group, row_group) in metadata.row_groups().iter().enumerate() {
        for (index, column) in row_group.columns().iter().enumerate() {
            let place = format!("row group {group}, column {index}");
            let start = match column.dictionary_page_offset() {
                Some(dictionary) => dictionary.min(column.data_page_offset()),
                None => column.data_page_offset(),
            };
            let size = column.compressed_size();
            let (Ok(start), Ok(size)) = (u64::try_from(start), u64::try_from(size)) else {
                return Err(format!("{place}: a negative offset or size"));
            };
            let end = start
                .checked_add(size)
                .filter(|&end| end <= file_bytes)
                .ok_or_else(|| {
                    format!(
                        "{place}: its {size} bytes at offset {start} lie outside the file of \
                         {file_bytes} bytes"
                    )
                })?;
            check_chunk(file, start, end, &place)?;
        }
    }
    Ok(())
}

/// Walks the pages of one column chunk, `[start, end)` of the file.
fn check_chunk(file: &File, start: u64, end: u64, place: &str) -> Result<(), String> {
    let mut at = start;
    while at < end {
        let header = read_header(file, at, end)
            .map_err(|reason| format!("{place}: the page header at byte {at} {reason}"))?;
        let body_end = (at + header.length as u64)
            .checked_add(header.compressed)
            .filter(|&body_end| body_end <= end)
            .ok_or_else(|| {
                format!(
                    "{place}: the page at byte {at} declares {} bytes, more than its column \
                     chunk holds",
                    header.compressed
                )
            })?;
        let most = header
            .compressed
            .saturating_mul(SNAPPY_MAX_RATIO)
            .saturating_add(SMALL_PAGE_BYTES);
        if header.uncompressed > most {
            return Err(format!(
                "{place}: the page at byte {at} declares {} bytes once decompressed, more than \
                 its {} bytes can hold",
                header.uncompressed, header.compressed
            ));
        }
        at = body_end;
    }
    Ok(())
}

/// What a page header says, and its own length in bytes.
#[derive(Debug, PartialEq, Eq)]
struct PageHeader {
    length: usize,
    uncompressed: u64,
    compressed: u64,
}

/// Reads the page header at `at`, with a window that grows (up to the chunk's end) while the
/// header runs past it.
fn read_header(file: &File, at: u64, end: u64) -> Result<PageHeader, String> {
    let mut window = 4096u64.min(end - at);
    loop {
        let mut bytes = vec![0u8; window as usize];
        file.read_exact_at(&mut bytes, at)
            .map_err(|e| format!("cannot be read: {e}"))?;
        match parse_header(&bytes) {
            Ok(header) => return Ok(header),
            Err(Short::More) if window < end - at => {
                window = window.saturating_mul(4).min(end - at);
            }
            Err(Short::More) => return Err("runs past its column chunk".to_string()),
            Err(Short::Bad(reason)) => return Err(reason),
        }
    }
}

/// Why a header could not be read from the bytes at hand.
#[derive(Debug, PartialEq, Eq)]
enum Short {
    /// The bytes end before the header does.
    More,
    Bad(String),
}

struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn byte(&mut self) -> Result<u8, Short> {
        let byte = *self.bytes.get(self.at).ok_or(Short::More)?;
        self.at += 1;
        Ok(byte)
    }

    fn skip_bytes(&mut self, count: u64) -> Result<(), Short> {
        let count = usize::try_from(count).map_err(|_| Short::More)?;
        let after = self.at.checked_add(count).ok_or(Short::More)?;
        if after > self.bytes.len() {
            return Err(Short::More);
        }
        self.at = after;
        Ok(())
    }

    /// An unsigned LEB128 varint (at most 10 bytes).
    fn varint(&mut self) -> Result<u64, Short> {
        let mut value = 0u64;
        for shift in (0..70).step_by(7) {
            let byte = self.byte()?;
            value |= u64::from(byte & 0x7f).checked_shl(shift).unwrap_or(0);
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(Short::Bad("holds a varint longer than 10 bytes".into()))
    }

    fn zigzag(&mut self) -> Result<i64, Short> {
        let raw = self.varint()?;
        Ok((raw >> 1) as i64 ^ -((raw & 1) as i64))
    }

    /// Skips one value of compact type `kind`.
    fn skip(&mut self, kind: u8, depth: usize) -> Result<(), Short> {
        if depth > MAX_DEPTH {
            return Err(Short::Bad(format!("nests deeper than {MAX_DEPTH}")));
        }
        match kind {
            // Booleans as field values are in the type; as list elements one byte.
            1 | 2 => Ok(()),
            3 => self.byte().map(|_| ()),
            4..=6 => self.varint().map(|_| ()),
            7 => self.skip_bytes(8),
            8 => {
                let length = self.varint()?;
                self.skip_bytes(length)
            }
            9 | 10 => {
                let header = self.byte()?;
                let count = match header >> 4 {
                    15 => self.varint()?,
                    small => u64::from(small),
                };
                let element = header & 0x0f;
                for _ in 0..count {
                    if matches!(element, 1 | 2) {
                        self.byte()?;
                    } else {
                        self.skip(element, depth + 1)?;
                    }
                }
                Ok(())
            }
            11 => {
                let count = self.varint()?;
                if count == 0 {
                    return Ok(());
                }
                let kinds = self.byte()?;
                for _ in 0..count {
                    for element in [kinds >> 4, kinds & 0x0f] {
                        if matches!(element, 1 | 2) {
                            self.byte()?;
                        } else {
                            self.skip(element, depth + 1)?;
                        }
                    }
                }
                Ok(())
            }
            12 => self.skip_struct(depth + 1),
            other => Err(Short::Bad(format!("holds an unknown Thrift type {other}"))),
        }
    }

    fn skip_struct(&mut self, depth: usize) -> Result<(), Short> {
        loop {
            let header = self.byte()?;
            if header == 0 {
                return Ok(());
            }
            if header >> 4 == 0 {
                self.zigzag()?;
            }
            self.skip(header & 0x0f, depth)?;
        }
    }
}

/// Parses a `PageHeader` at the start of `bytes`.
fn parse_header(bytes: &[u8]) -> Result<PageHeader, Short> {
    let mut cursor = Cursor { bytes, at: 0 };
    let (mut uncompressed, mut compressed) = (None, None);
    let mut field: i64 = 0;
    loop {
        let header = cursor.byte()?;
        if header == 0 {
            break;
        }
        field = match header >> 4 {
            0 => cursor.zigzag()?,
            delta => field + i64::from(delta),
        };
        let kind = header & 0x0f;
        if kind == 5 && (field == 2 || field == 3) {
            let value = cursor.zigzag()?;
            let value = u64::try_from(value)
                .map_err(|_| Short::Bad(format!("declares a negative size ({value})")))?;
            if field == 2 {
                uncompressed = Some(value);
            } else {
                compressed = Some(value);
            }
        } else {
            cursor.skip(kind, 0)?;
        }
    }
    match (uncompressed, compressed) {
        (Some(uncompressed), Some(compressed)) => Ok(PageHeader {
            length: cursor.at,
            uncompressed,
            compressed,
        }),
        _ => Err(Short::Bad("lacks its page sizes".into())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A compact-protocol page header: type 0 (data page), the two sizes, then a nested
    /// struct with one i32 and a binary (like a data page header with statistics).
    fn header(uncompressed: i32, compressed: i32) -> Vec<u8> {
        let zigzag = |v: i64| ((v << 1) ^ (v >> 63)) as u64;
        let varint = |mut v: u64, out: &mut Vec<u8>| loop {
            let byte = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                out.push(byte);
                break;
            }
            out.push(byte | 0x80);
        };
        let mut out = vec![0x15];
        varint(zigzag(0), &mut out);
        out.push(0x15);
        varint(zigzag(i64::from(uncompressed)), &mut out);
        out.push(0x15);
        varint(zigzag(i64::from(compressed)), &mut out);
        // Field 5 (delta 2): a struct holding field 1, an i32, and field 2, a binary.
        out.push(0x2c);
        out.push(0x15);
        varint(zigzag(7), &mut out);
        out.push(0x18);
        varint(3, &mut out);
        out.extend_from_slice(b"abc");
        out.push(0);
        out.push(0);
        out
    }

    #[test]
    fn page_sizes_are_read_and_the_rest_skipped() {
        let bytes = header(1000, 400);
        assert_eq!(
            parse_header(&bytes),
            Ok(PageHeader {
                length: bytes.len(),
                uncompressed: 1000,
                compressed: 400
            })
        );
        assert_eq!(parse_header(&bytes[..bytes.len() - 3]), Err(Short::More));
        assert!(matches!(parse_header(&header(-1, 4)), Err(Short::Bad(_))));
    }

    #[test]
    fn a_page_claiming_more_than_its_chunk_or_codec_allows_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("chunk.bin");
        let write = |bytes: &[u8]| {
            std::fs::write(&path, bytes).unwrap();
            File::open(&path).unwrap()
        };
        let mut good = header(100, 10);
        good.extend_from_slice(&[0; 10]);
        let file = write(&good);
        assert_eq!(check_chunk(&file, 0, good.len() as u64, "c"), Ok(()));

        let mut lying = header(i32::MAX, 10);
        lying.extend_from_slice(&[0; 10]);
        let file = write(&lying);
        let error = check_chunk(&file, 0, lying.len() as u64, "c").unwrap_err();
        assert!(error.contains("once decompressed"), "{error}");

        let mut long = header(100, i32::MAX);
        long.extend_from_slice(&[0; 10]);
        let file = write(&long);
        let error = check_chunk(&file, 0, long.len() as u64, "c").unwrap_err();
        assert!(
            error.contains("more than its column chunk holds"),
            "{error}"
        );
    }
}
