//! OMG CDR (little-endian, the encapsulation ROS 2 and MCAP's `cdr` encoding use): the bytes
//! of ROS 2 messages, written and read field by field.
//!
//! Each primitive is aligned to its own size, counted from after the 4-byte encapsulation
//! header; strings are a `u32` length that counts their closing NUL, sequences a `u32` count.

/// The encapsulation header: CDR, little-endian.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Writes one message.
pub struct CdrWriter {
    bytes: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A message with its header.
    pub fn new() -> Self {
        CdrWriter {
            bytes: HEADER.to_vec(),
        }
    }

    fn align(&mut self, size: usize) {
        let offset = self.bytes.len() - HEADER.len();
        let padding = (size - offset % size) % size;
        self.bytes.extend(std::iter::repeat_n(0, padding));
    }

    /// A `uint8`, `bool` or `char`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes.push(v);
        self
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.bytes.extend(v.to_le_bytes());
        self
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.bytes.extend(v.to_le_bytes());
        self
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.bytes.extend(v.to_le_bytes());
        self
    }

    /// A `string`.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.bytes.extend(s.as_bytes());
        self.bytes.push(0);
        self
    }

    /// A sequence's (or `uint8[]`'s) element count.
    pub fn count(&mut self, n: usize) -> &mut Self {
        self.u32(n as u32)
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, data: &[u8]) -> &mut Self {
        self.count(data.len());
        self.bytes.extend(data);
        self
    }

    /// A `float64[]` (`fixed`: a `float64[N]`, which has no count).
    pub fn f64s(&mut self, values: &[f64], fixed: bool) -> &mut Self {
        if !fixed {
            self.count(values.len());
        }
        for &v in values {
            self.f64(v);
        }
        self
    }

    /// A `string[]`.
    pub fn strings<S: AsRef<str>>(&mut self, values: &[S]) -> &mut Self {
        self.count(values.len());
        for v in values {
            self.string(v.as_ref());
        }
        self
    }

    /// The message.
    pub fn finish(self) -> Vec<u8> {
        self.bytes
    }
}

/// Reads one message, field by field in its definition's order.
pub struct CdrReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the header.
    ///
    /// # Errors
    /// Not little-endian CDR.
    pub fn new(bytes: &'a [u8]) -> Result<Self, String> {
        match bytes.get(..4) {
            Some(h) if h[..2] == HEADER[..2] => Ok(CdrReader {
                bytes,
                at: HEADER.len(),
            }),
            Some(h) => Err(format!(
                "CDR encapsulation {h:02x?} is not little-endian CDR (00 01)"
            )),
            None => Err("shorter than the CDR header".into()),
        }
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        let offset = self.at - HEADER.len();
        self.at += (align - offset % align) % align;
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let Some(end) = end else {
            return Err(format!(
                "the message ends at byte {} where {n} more were expected at {}",
                self.bytes.len(),
                self.at
            ));
        };
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    /// A `uint8` or `bool`.
    ///
    /// # Errors
    /// The message ends.
    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    /// A `uint32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// An `int32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn i32(&mut self) -> Result<i32, String> {
        Ok(self.u32()? as i32)
    }

    /// A `float64`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f64(&mut self) -> Result<f64, String> {
        let b = self.take(8, 8)?;
        Ok(f64::from_le_bytes(b.try_into().expect("8 bytes")))
    }

    /// A `string`.
    ///
    /// # Errors
    /// The message ends, or the string is not NUL-terminated UTF-8.
    pub fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let b = self.take(n, 1)?;
        match b.split_last() {
            Some((0, text)) => String::from_utf8(text.to_vec())
                .map_err(|_| "a string field is not UTF-8".to_string()),
            _ => Err("a string field is not NUL-terminated".into()),
        }
    }

    /// A `uint8[]`.
    ///
    /// # Errors
    /// The message ends.
    pub fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n, 1)
    }

    /// A `float64[]`, or a `float64[N]` when `fixed` is `Some(N)`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f64s(&mut self, fixed: Option<usize>) -> Result<Vec<f64>, String> {
        let n = match fixed {
            Some(n) => n,
            None => self.u32()? as usize,
        };
        if n > self.bytes.len() / 8 {
            return Err(format!(
                "a float64 sequence of {n} is longer than the message"
            ));
        }
        (0..n).map(|_| self.f64()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_are_aligned_from_after_the_header_and_read_back() {
        let mut w = CdrWriter::new();
        w.u8(7)
            .f64(1.5)
            .string("ab")
            .u32(9)
            .bytes(&[1, 2, 3])
            .f64s(&[2.0, -1.0], false);
        let bytes = w.finish();
        // u8 at 0, f64 padded to 8, string length at 16, "ab\0" at 20..23, u32 at 24.
        assert_eq!(&bytes[..4], &HEADER);
        assert_eq!(bytes[4], 7);
        assert_eq!(&bytes[12..20], &1.5f64.to_le_bytes());
        assert_eq!(&bytes[20..27], &[3, 0, 0, 0, b'a', b'b', 0]);
        assert_eq!(&bytes[28..32], &9u32.to_le_bytes());
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.u32().unwrap(), 9);
        assert_eq!(r.bytes().unwrap(), &[1, 2, 3]);
        assert_eq!(r.f64s(None).unwrap(), vec![2.0, -1.0]);
        assert!(r.u8().unwrap_err().contains("ends"));
    }

    #[test]
    fn malformed_messages_say_what_is_wrong() {
        assert!(CdrReader::new(&[0, 0, 0, 0]).is_err());
        assert!(CdrReader::new(&[0, 1]).is_err());
        let mut w = CdrWriter::new();
        w.u32(1000);
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert!(r.bytes().unwrap_err().contains("1000 more"));
        let mut r = CdrReader::new(&bytes).unwrap();
        assert!(r.f64s(None).unwrap_err().contains("longer"));
    }
}
