//! Helpers shared by the readers: byte and line handling, number parsing, message clipping, and the
//! triangle builder (fans, strips, index checks).

use super::*;

// ---------------------------------------------------------------------------------------------
// Small helpers
// ---------------------------------------------------------------------------------------------

pub(super) fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

pub(super) fn trim_ascii(mut b: &[u8]) -> &[u8] {
    while let [first, rest @ ..] = b {
        if first.is_ascii_whitespace() {
            b = rest;
        } else {
            break;
        }
    }
    while let [rest @ .., last] = b {
        if last.is_ascii_whitespace() {
            b = rest;
        } else {
            break;
        }
    }
    b
}

pub(super) fn line_str(raw: &[u8], line: u64) -> Result<&str, ReadError> {
    std::str::from_utf8(raw)
        .map_err(|_| syntax(Position::Line(line), "line is not valid UTF-8 text"))
}

pub(super) fn parse_f64(tok: &str, at: Position, what: &str) -> Result<f64, ReadError> {
    tok.parse::<f64>()
        .map_err(|_| syntax(at, format!("`{}` is not a number ({what})", clip(tok))))
}

pub(super) fn clip(s: &str) -> String {
    if s.chars().count() > 40 {
        let mut t: String = s.chars().take(40).collect();
        t.push('…');
        t
    } else {
        s.to_string()
    }
}

/// At most 256 bytes of a message (on a character boundary), marked when cut: serde quotes an
/// offending string whole, and an input's megabyte-long string must not become the error.
pub(super) fn clip_message(s: &str) -> String {
    if s.len() <= 256 {
        return s.to_string();
    }
    format!("{}…", &s[..s.floor_char_boundary(256)])
}

/// Turns index lists into triangles: polygon fans or strips with `-1` restarts; drops
/// degenerate triangles; checks every index against the vertex count.
pub(super) struct TriBuilder {
    pub(super) strip: bool,
    pub(super) vertices: u64,
    pub(super) offset: u64,
    pub(super) n: usize,
    pub(super) first: u32,
    pub(super) a: u32,
    pub(super) b: u32,
    pub(super) tris: Vec<[u32; 3]>,
}

impl TriBuilder {
    pub(super) fn new(vertices: u64) -> Self {
        TriBuilder {
            strip: false,
            vertices,
            offset: 0,
            n: 0,
            first: 0,
            a: 0,
            b: 0,
            tris: Vec::new(),
        }
    }
    pub(super) fn begin(&mut self, strip: bool) {
        self.strip = strip;
        self.n = 0;
    }
    pub(super) fn push(&mut self, idx: i64, at: Position) -> Result<(), ReadError> {
        if self.strip && idx == -1 {
            self.n = 0;
            return Ok(());
        }
        let full = idx.checked_add(self.offset as i64).unwrap_or(-1);
        if idx < 0 || full < 0 || full as u64 >= self.vertices || full > u32::MAX as i64 {
            return Err(ReadError::IndexOutOfRange {
                index: idx,
                vertices: self.vertices,
                at,
            });
        }
        let v = full as u32;
        match self.n {
            0 => {
                self.first = v;
                self.a = v;
            }
            1 => self.b = v,
            n => {
                let t = if !self.strip {
                    [self.first, self.b, v]
                } else if n % 2 == 0 {
                    [self.a, self.b, v]
                } else {
                    [self.b, self.a, v]
                };
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                    self.tris.push(t);
                }
                self.a = self.b;
                self.b = v;
            }
        }
        self.n += 1;
        Ok(())
    }
}
