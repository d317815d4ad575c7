//! XYZ / CSV text: `x y z` per line.

use super::*;

// ---------------------------------------------------------------------------------------------
// XYZ / CSV
// ---------------------------------------------------------------------------------------------

pub(super) fn xyz_tokens(s: &str) -> impl Iterator<Item = &str> {
    s.split(|c: char| c.is_ascii_whitespace() || c == ',' || c == ';')
        .filter(|t| !t.is_empty())
}

pub(super) fn read_xyz(b: &[u8]) -> Result<Vec<DVec3>, ReadError> {
    let b = b.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(b);
    let mut points: Vec<DVec3> = Vec::new();
    let mut seen_content = false;
    for (i, raw) in b.split(|&c| c == b'\n').enumerate() {
        let line = i as u64 + 1;
        let raw = match raw.iter().position(|&c| c == b'#') {
            Some(h) => &raw[..h],
            None => raw,
        };
        let t = trim_ascii(raw);
        if t.is_empty() {
            continue;
        }
        let at = Position::Line(line);
        let s = line_str(t, line)?;
        let mut toks = xyz_tokens(s);
        let mut c = [0.0f64; 3];
        let mut got = 0;
        let mut bad: Option<&str> = None;
        for slot in c.iter_mut() {
            match toks.next() {
                Some(tok) => match tok.parse::<f64>() {
                    Ok(v) => {
                        *slot = v;
                        got += 1;
                    }
                    Err(_) => {
                        bad.get_or_insert(tok);
                    }
                },
                None => break,
            }
        }
        let first = !seen_content;
        seen_content = true;
        if first && (got == 0 || (bad.is_none() && got < 3)) {
            continue; // header line: column names or a point count
        }
        if let Some(tok) = bad {
            return Err(syntax(at, format!("`{}` is not a number", clip(tok))));
        }
        if got < 3 {
            return Err(syntax(
                at,
                format!("expected three numbers x y z, found {got}"),
            ));
        }
        let p = DVec3::from_array(c);
        if !p.is_finite() {
            return Err(ReadError::NonFinite {
                index: points.len(),
                at: Some(at),
            });
        }
        points.push(p);
    }
    Ok(points)
}
