//! Format detection from the content.

use super::*;

/// Guesses the format from the content: PLY magic (`ply` line), glTF binary magic (`glTF`) or
/// JSON with an `"asset"` key, OBJ (`v ` lines), else text whose first data line holds at least
/// three numbers (after an optional header line) is XYZ. `None` when nothing fits.
pub fn detect_format(bytes: &[u8]) -> Option<Format> {
    let b = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    if b.starts_with(b"ply\n") || b.starts_with(b"ply\r") || b == b"ply" {
        return Some(Format::Ply);
    }
    if b.starts_with(b"glTF") {
        return Some(Format::Gltf);
    }
    let first = b.iter().position(|c| !c.is_ascii_whitespace());
    if let Some(i) = first {
        if b[i] == b'{' {
            let head = &b[..b.len().min(1 << 20)];
            if contains(head, b"\"asset\"") {
                return Some(Format::Gltf);
            }
            return None;
        }
    }
    let mut content_lines = 0usize;
    let mut obj_keywords = false;
    for raw in b.split(|&c| c == b'\n') {
        let line = trim_ascii(raw);
        if line.is_empty() || line[0] == b'#' {
            continue;
        }
        if line.len() >= 2 && line[0] == b'v' && (line[1] == b' ' || line[1] == b'\t') {
            return Some(Format::Obj);
        }
        let Ok(s) = std::str::from_utf8(line) else {
            return None;
        };
        let first_tok = s.split_ascii_whitespace().next().unwrap_or("");
        if matches!(
            first_tok,
            "vn" | "vt" | "vp" | "f" | "o" | "g" | "s" | "l" | "p" | "mtllib" | "usemtl"
        ) {
            obj_keywords = true;
            content_lines += 1;
            if content_lines > 10_000 {
                return None;
            }
            continue;
        }
        if obj_keywords {
            return None;
        }
        let toks: Vec<&str> = xyz_tokens(s).take(3).collect();
        if toks.len() == 3 && toks.iter().all(|t| t.parse::<f64>().is_ok()) {
            return Some(Format::Xyz);
        }
        content_lines += 1;
        if content_lines > 1 {
            return None; // only one header line is allowed before the data
        }
    }
    None
}
