//! Length checks of MCAP records before the `mcap` crate parses them: binrw reserves a
//! string's declared length before it reads it, so a record must not claim more than it holds.

use mcap::records::Record;

/// `mcap::parse_record` after [`check_lengths`]: the `mcap` crate (through binrw) reserves
/// a string's declared length before it reads it, so a four-byte length of 4 GiB in a 30-byte
/// record would allocate 4 GiB (found by fuzzing under a 1 GiB address-space limit).
pub fn parse_record(opcode: u8, body: &[u8]) -> Result<Record<'_>, mcap::McapError> {
    check_lengths(opcode, body)?;
    mcap::parse_record(opcode, body)
}

/// Refuses a record whose length-prefixed strings, byte arrays or maps claim more bytes than
/// the record holds, walking the layouts of the MCAP specification (mcap.dev, "Records").
/// Fixed fields are skipped; a record too short for them is left to the parser's own error.
pub fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), mcap::McapError> {
    use mcap::records::op;
    #[derive(Clone, Copy)]
    enum Field {
        Fixed(usize),
        /// u32 length, then that many bytes (strings, schema data, maps, index arrays).
        Prefixed32,
        /// A u32-length map of (string, string) pairs, each string checked.
        StringMap,
        /// u64 length, then that many bytes (chunk records, attachment data).
        Prefixed64,
    }
    use Field::{Fixed, Prefixed32 as S, Prefixed64, StringMap};
    let layout: &[Field] = match opcode {
        op::HEADER => &[S, S],
        op::SCHEMA => &[Fixed(2), S, S, S],
        op::CHANNEL => &[Fixed(4), S, S, StringMap],
        op::CHUNK => &[Fixed(28), S, Prefixed64],
        op::MESSAGE_INDEX => &[Fixed(2), S],
        op::CHUNK_INDEX => &[Fixed(32), S, Fixed(8), S],
        op::ATTACHMENT => &[Fixed(16), S, S, Prefixed64],
        op::ATTACHMENT_INDEX => &[Fixed(40), S, S],
        op::STATISTICS => &[Fixed(42), S],
        op::METADATA => &[S, StringMap],
        op::METADATA_INDEX => &[Fixed(16), S],
        _ => &[],
    };
    let too_long = || mcap::McapError::RecordTooShort {
        opcode,
        len: body.len() as u64,
        expected: body.len() as u64 + 1,
    };
    let prefixed = |at: usize, width: usize, within: usize| -> Result<usize, mcap::McapError> {
        if at + width > within {
            // Too short for the length itself: the parser reports it.
            return Ok(within);
        }
        let mut raw = [0u8; 8];
        raw[..width].copy_from_slice(&body[at..at + width]);
        let length = usize::try_from(u64::from_le_bytes(raw)).map_err(|_| too_long())?;
        (at + width)
            .checked_add(length)
            .filter(|&end| end <= within)
            .ok_or_else(too_long)
    };
    let mut at = 0;
    for field in layout {
        at = match *field {
            Fixed(bytes) => (at + bytes).min(body.len()),
            S => prefixed(at, 4, body.len())?,
            Prefixed64 => prefixed(at, 8, body.len())?,
            StringMap => {
                let end = prefixed(at, 4, body.len())?;
                let mut inner = (at + 4).min(end);
                while inner < end {
                    inner = prefixed(inner, 4, end)?;
                    inner = prefixed(inner, 4, end)?;
                }
                end
            }
        };
    }
    Ok(())
}
