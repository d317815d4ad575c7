//! Wavefront OBJ: `v` and `f` lines.

use super::*;

// ---------------------------------------------------------------------------------------------
// OBJ
// ---------------------------------------------------------------------------------------------

pub(super) fn read_obj(b: &[u8], faces: bool) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ReadError> {
    let mut points: Vec<DVec3> = Vec::new();
    // Faces are resolved after all vertices are known (forward references); stored flat.
    let mut face_idx: Vec<i64> = Vec::new();
    let mut face_lists: Vec<(u64, usize)> = Vec::new(); // (line, end in face_idx)
    for (i, raw) in b.split(|&c| c == b'\n').enumerate() {
        let line = i as u64 + 1;
        let t = trim_ascii(raw);
        if t.len() < 2 || !(t[1] == b' ' || t[1] == b'\t') {
            continue;
        }
        let at = Position::Line(line);
        match t[0] {
            b'v' => {
                let s = line_str(&t[2..], line)?;
                let mut toks = s.split_ascii_whitespace();
                let mut c = [0.0; 3];
                for (j, name) in ["x", "y", "z"].iter().enumerate() {
                    let tok = toks
                        .next()
                        .ok_or_else(|| syntax(at, "a `v` line needs three coordinates x y z"))?;
                    c[j] = parse_f64(tok, at, name)?;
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
            b'f' if faces => {
                let s = line_str(&t[2..], line)?;
                for tok in s.split_ascii_whitespace() {
                    let head = tok.split('/').next().unwrap_or("");
                    let k: i64 = head.parse().map_err(|_| {
                        syntax(at, format!("`{}` is not a vertex reference", clip(tok)))
                    })?;
                    let abs = if k > 0 {
                        k - 1
                    } else if k < 0 {
                        let a = points.len() as i64 + k;
                        if a < 0 {
                            return Err(ReadError::IndexOutOfRange {
                                index: k,
                                vertices: points.len() as u64,
                                at,
                            });
                        }
                        a
                    } else {
                        return Err(syntax(at, "vertex reference 0 (OBJ indices start at 1)"));
                    };
                    face_idx.push(abs);
                }
                face_lists.push((line, face_idx.len()));
            }
            _ => {}
        }
    }
    let mut tb = TriBuilder::new(points.len() as u64);
    let mut start = 0;
    for &(line, end) in &face_lists {
        tb.begin(false);
        for &k in &face_idx[start..end] {
            tb.push(k, Position::Line(line)).map_err(|e| match e {
                ReadError::IndexOutOfRange { vertices, at, .. } => ReadError::IndexOutOfRange {
                    index: k + 1,
                    vertices,
                    at,
                },
                e => e,
            })?;
        }
        start = end;
    }
    Ok((points, tb.tris))
}
