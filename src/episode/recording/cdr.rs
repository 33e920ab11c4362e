//! A minimal OMG CDR (XCDR1, little-endian) encoder and decoder, enough for the ROS 2 message
//! types of the episode layout. ROS 2 serializes a message as a 4-byte encapsulation header
//! (`00 01 00 00` = CDR little-endian) followed by the fields; every primitive is aligned to its
//! own size counted from the end of that header; strings are a u32 length that includes the
//! terminating NUL, the bytes and the NUL; sequences are a u32 count then the elements; fixed
//! arrays have no count. The decoder checks every length against the bytes left, so a corrupt
//! message is an error, never a panic or a huge allocation.

/// Encapsulation header of little-endian plain CDR (the only kind rclcpp writes on x86/ARM).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Builds one CDR message.
pub struct CdrWriter {
    buffer: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    pub fn new() -> Self {
        let mut buffer = Vec::with_capacity(64);
        buffer.extend_from_slice(&CDR_LE_HEADER);
        Self { buffer }
    }

    /// Pads so the next field starts at a multiple of `size` after the encapsulation header.
    fn align(&mut self, size: usize) {
        while !(self.buffer.len() - 4).is_multiple_of(size) {
            self.buffer.push(0);
        }
    }

    pub fn bool(&mut self, value: bool) {
        self.buffer.push(value as u8);
    }
    pub fn u8(&mut self, value: u8) {
        self.buffer.push(value);
    }
    pub fn u32(&mut self, value: u32) {
        self.align(4);
        self.buffer.extend_from_slice(&value.to_le_bytes());
    }
    pub fn i32(&mut self, value: i32) {
        self.align(4);
        self.buffer.extend_from_slice(&value.to_le_bytes());
    }
    pub fn f64(&mut self, value: f64) {
        self.align(8);
        self.buffer.extend_from_slice(&value.to_le_bytes());
    }
    pub fn string(&mut self, value: &str) {
        self.u32(value.len() as u32 + 1);
        self.buffer.extend_from_slice(value.as_bytes());
        self.buffer.push(0);
    }
    /// `uint8[]`: count then raw bytes (no alignment beyond the count's).
    pub fn bytes(&mut self, value: &[u8]) {
        self.u32(value.len() as u32);
        self.buffer.extend_from_slice(value);
    }
    /// `float64[]`.
    pub fn f64_sequence(&mut self, values: &[f64]) {
        self.u32(values.len() as u32);
        self.f64_array(values);
    }
    /// `float64[N]`: no count.
    pub fn f64_array(&mut self, values: &[f64]) {
        for &v in values {
            self.f64(v);
        }
    }
    /// `string[]`.
    pub fn string_sequence(&mut self, values: &[String]) {
        self.u32(values.len() as u32);
        for v in values {
            self.string(v);
        }
    }
    pub fn finish(self) -> Vec<u8> {
        self.buffer
    }
}

/// Reads one CDR message; every getter names the field it was reading when it fails.
pub struct CdrReader<'a> {
    data: &'a [u8],
    position: usize,
}

/// Why a CDR message could not be decoded: the field and the byte offset.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CdrError {
    pub field: &'static str,
    pub offset: usize,
    pub reason: &'static str,
}

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "CDR field `{}` at byte {}: {}",
            self.field, self.offset, self.reason
        )
    }
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header (only little-endian plain CDR is accepted).
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 {
            return Err(CdrError {
                field: "encapsulation",
                offset: 0,
                reason: "message shorter than the 4-byte CDR header",
            });
        }
        if data[0..2] != CDR_LE_HEADER[0..2] {
            return Err(CdrError {
                field: "encapsulation",
                offset: 0,
                reason: "not little-endian plain CDR (expected 00 01)",
            });
        }
        Ok(Self { data, position: 4 })
    }

    fn error(&self, field: &'static str, reason: &'static str) -> CdrError {
        CdrError {
            field,
            offset: self.position,
            reason,
        }
    }

    fn align(&mut self, size: usize) {
        let rem = (self.position - 4) % size;
        if rem != 0 {
            self.position += size - rem;
        }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self
            .position
            .checked_add(n)
            .filter(|&end| end <= self.data.len())
            .ok_or_else(|| self.error(field, "message ends early"))?;
        let slice = &self.data[self.position..end];
        self.position = end;
        Ok(slice)
    }

    pub fn bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        Ok(self.take(1, field)?[0] != 0)
    }
    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(1, field)?[0])
    }
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        Ok(self.u32(field)? as i32)
    }
    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        self.align(8);
        let b = self.take(8, field)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }
    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let n = self.u32(field)? as usize;
        let bytes = self.take(n, field)?;
        // The length counts the NUL terminator; tolerate writers that omit it.
        let text = match bytes.split_last() {
            Some((0, rest)) => rest,
            _ => bytes,
        };
        String::from_utf8(text.to_vec()).map_err(|_| self.error(field, "string is not UTF-8"))
    }
    /// `uint8[]`, borrowed from the message.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.u32(field)? as usize;
        self.take(n, field)
    }
    pub fn f64_sequence(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.u32(field)? as usize;
        // Each element needs 8 bytes: refuse counts the message cannot hold before allocating.
        if n > (self.data.len() - self.position.min(self.data.len())) / 8 {
            return Err(self.error(field, "sequence count exceeds the message"));
        }
        (0..n).map(|_| self.f64(field)).collect()
    }
    pub fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }
    pub fn string_sequence(&mut self, field: &'static str) -> Result<Vec<String>, CdrError> {
        let n = self.u32(field)? as usize;
        // Each string needs at least its 4-byte length.
        if n > (self.data.len() - self.position.min(self.data.len())) / 4 {
            return Err(self.error(field, "sequence count exceeds the message"));
        }
        (0..n).map(|_| self.string(field)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_hand_encoded_bytes() {
        // A std_msgs/Header {stamp {sec 1, nanosec 2}, frame_id "ab"} followed by a float64
        // 1.0: header, i32, u32, string len 3 + "ab\0", pad to 8 (offset 15 -> 16), f64.
        let mut w = CdrWriter::new();
        w.i32(1);
        w.u32(2);
        w.string("ab");
        w.f64(1.0);
        let bytes = w.finish();
        let mut expected = vec![
            0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0,
        ];
        expected.push(0);
        expected.extend_from_slice(&1.0f64.to_le_bytes());
        assert_eq!(bytes, expected);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.i32("sec").unwrap(), 1);
        assert_eq!(r.u32("nanosec").unwrap(), 2);
        assert_eq!(r.string("frame_id").unwrap(), "ab");
        assert_eq!(r.f64("x").unwrap(), 1.0);
        assert!(r.f64("past the end").is_err());
    }

    #[test]
    fn corrupt_lengths_are_errors() {
        let mut w = CdrWriter::new();
        w.u32(u32::MAX); // a sequence count no message can hold
        let bytes = w.finish();
        assert!(CdrReader::new(&bytes).unwrap().f64_sequence("d").is_err());
        assert!(CdrReader::new(&bytes).unwrap().bytes("data").is_err());
        assert!(CdrReader::new(&bytes).unwrap().string("s").is_err());
        assert!(CdrReader::new(&[0, 0, 0, 0]).is_err()); // big-endian header
    }
}
