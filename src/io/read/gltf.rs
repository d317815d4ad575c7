//! glTF / GLB: `POSITION` accessors and triangle primitives.

use super::*;

// ---------------------------------------------------------------------------------------------
// glTF / GLB
// ---------------------------------------------------------------------------------------------

pub(super) fn gltf_err(m: impl Into<String>) -> ReadError {
    ReadError::Gltf(m.into())
}

pub(super) fn base64_decode(s: &str) -> Result<Vec<u8>, ReadError> {
    let mut out = Vec::with_capacity(s.len() / 4 * 3);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in s.bytes() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            b'=' => break,
            b' ' | b'\n' | b'\r' | b'\t' => continue,
            _ => return Err(gltf_err("invalid base64 in a data: URI")),
        };
        acc = (acc << 6) | v as u32;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Ok(out)
}

/// The bytes of an accessor: (data starting at the first element, stride, count), every index
/// and range checked (the raw JSON is used, not the `gltf` document API, which indexes without
/// checks on unvalidated input).
pub(super) fn accessor_bytes<'b>(
    root: &::gltf::json::Root,
    i: usize,
    elem: usize,
    buffers: &'b [Cow<'b, [u8]>],
) -> Result<(&'b [u8], usize, usize), ReadError> {
    let acc = root
        .accessors
        .get(i)
        .ok_or_else(|| gltf_err(format!("accessor {i} does not exist")))?;
    if acc.sparse.is_some() {
        return Err(gltf_err(format!("accessor {i} is sparse (not supported)")));
    }
    let vi = acc
        .buffer_view
        .ok_or_else(|| gltf_err(format!("accessor {i} has no buffer view")))?
        .value();
    let view = root
        .buffer_views
        .get(vi)
        .ok_or_else(|| gltf_err(format!("accessor {i} refers to a missing buffer view {vi}")))?;
    let buf = buffers
        .get(view.buffer.value())
        .ok_or_else(|| gltf_err(format!("buffer view {vi} refers to a missing buffer")))?;
    let stride = view.byte_stride.map_or(elem, |s| s.0);
    if stride < elem {
        return Err(gltf_err(format!(
            "buffer view {vi}: byteStride {stride} is smaller than an element"
        )));
    }
    let to_usize = |v: u64| usize::try_from(v).ok();
    let voff = view.byte_offset.map_or(Some(0), |o| to_usize(o.0));
    let vend = voff
        .zip(to_usize(view.byte_length.0))
        .and_then(|(o, l)| o.checked_add(l).map(|e| (o, e)))
        .filter(|&(_, e)| e <= buf.len());
    let Some((voff, vend)) = vend else {
        return Err(gltf_err(format!(
            "buffer view {vi} lies outside its buffer"
        )));
    };
    let vbytes = &buf[voff..vend];
    let count = to_usize(acc.count.0).unwrap_or(usize::MAX);
    let aoff = acc
        .byte_offset
        .map_or(Some(0), |o| to_usize(o.0))
        .unwrap_or(usize::MAX);
    if count == 0 {
        return Ok((&[], stride, 0));
    }
    let need = (count - 1)
        .checked_mul(stride)
        .and_then(|x| x.checked_add(elem))
        .and_then(|x| x.checked_add(aoff));
    match need {
        Some(n) if n <= vbytes.len() => Ok((&vbytes[aoff..], stride, count)),
        _ => Err(gltf_err(format!(
            "accessor {i} reads past the end of buffer view {vi}"
        ))),
    }
}

pub(super) fn read_gltf(
    bytes: &[u8],
    base: Option<&Path>,
    faces: bool,
) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ReadError> {
    use ::gltf::json::accessor::{ComponentType, Type};
    use ::gltf::json::mesh::{Mode, Semantic};
    use ::gltf::json::validation::Checked;
    if bytes.starts_with(b"glTF") {
        // The gltf crate subtracts 12 from the declared length without checking.
        if bytes.len() < 12 {
            return Err(ReadError::Truncated {
                at: Position::Offset(bytes.len() as u64),
                expected: "a 12-byte GLB header".into(),
            });
        }
        let len = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if len < 12 {
            return Err(gltf_err(format!(
                "GLB header declares a total length of {len} bytes"
            )));
        }
        if len as usize > bytes.len() {
            return Err(ReadError::Truncated {
                at: Position::Offset(bytes.len() as u64),
                expected: format!("{len} bytes as declared by the GLB header"),
            });
        }
    }
    // gltf's own validation can panic on dangling indices, so it is skipped and every index is
    // checked here instead.
    let g = ::gltf::Gltf::from_slice_without_validation(bytes)
        .map_err(|e| gltf_err(clip_message(&e.to_string())))?;
    let root = g.document.as_json();
    let mut buffers: Vec<Cow<[u8]>> = Vec::new();
    for (bi, buf) in root.buffers.iter().enumerate() {
        let data: Cow<[u8]> = match buf.uri.as_deref() {
            None => Cow::Borrowed(g.blob.as_deref().ok_or_else(|| {
                gltf_err(format!(
                    "buffer {bi} refers to a GLB binary chunk but there is none"
                ))
            })?),
            Some(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let b64 = rest
                        .split_once(";base64,")
                        .map(|x| x.1)
                        .ok_or_else(|| gltf_err("only base64 data: URIs are supported"))?;
                    Cow::Owned(base64_decode(b64)?)
                } else if let Some(dir) = base.filter(|_| !uri.contains(':')) {
                    let p = dir.join(uri);
                    Cow::Owned(std::fs::read(&p).map_err(|e| ReadError::Io {
                        path: p.display().to_string(),
                        message: e.to_string(),
                    })?)
                } else {
                    return Err(ReadError::ExternalReference { uri: clip(uri) });
                }
            }
        };
        if (data.len() as u64) < buf.byte_length.0 {
            return Err(gltf_err(format!(
                "buffer {bi} holds {} bytes but declares {}",
                data.len(),
                buf.byte_length.0
            )));
        }
        buffers.push(data);
    }
    // Memory follows the buffers' real size: primitives may share an accessor (read once),
    // but accessors that alias the same bytes, or primitives that re-read the same indices,
    // could otherwise multiply the output without bound.
    let buffer_bytes: usize = buffers.iter().map(|b| b.len()).sum();
    let mut index_budget = buffer_bytes;
    let mut read_positions: Vec<(usize, usize, usize)> = Vec::new(); // (accessor, first, count)
    let mut points: Vec<DVec3> = Vec::new();
    let mut tb = TriBuilder::new(0);
    let mut any_position = false;
    for mesh in &root.meshes {
        for prim in &mesh.primitives {
            let Some(ai) = prim.attributes.get(&Checked::Valid(Semantic::Positions)) else {
                continue;
            };
            let ai = ai.value();
            any_position = true;
            let (first, count) = match read_positions.iter().find(|r| r.0 == ai) {
                Some(&(_, first, count)) => (first, count),
                None => {
                    let acc = root
                        .accessors
                        .get(ai)
                        .ok_or_else(|| gltf_err(format!("accessor {ai} does not exist")))?;
                    let ok = matches!(acc.component_type, Checked::Valid(c) if c.0 == ComponentType::F32)
                        && matches!(acc.type_, Checked::Valid(Type::Vec3));
                    if !ok {
                        return Err(gltf_err(format!(
                            "POSITION accessor {ai} is not float32 VEC3 (the only supported layout)"
                        )));
                    }
                    let (data, stride, count) = accessor_bytes(root, ai, 12, &buffers)?;
                    if (points.len() + count).saturating_mul(12) > buffer_bytes {
                        return Err(gltf_err(format!(
                            "POSITION accessor {ai} overlaps other POSITION accessors: together \
                             they hold more points than the buffers' {buffer_bytes} bytes"
                        )));
                    }
                    let first = points.len();
                    points.reserve(count);
                    for e in 0..count {
                        let r = &data[e * stride..];
                        let f = |o: usize| {
                            f32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]) as f64
                        };
                        let p = DVec3::new(f(0), f(4), f(8));
                        if !p.is_finite() {
                            return Err(ReadError::NonFinite {
                                index: points.len(),
                                at: Some(Position::Accessor {
                                    accessor: ai,
                                    element: e,
                                }),
                            });
                        }
                        points.push(p);
                    }
                    read_positions.push((ai, first, count));
                    (first, count)
                }
            };
            if !faces {
                continue;
            }
            let strip = match prim.mode {
                Checked::Valid(Mode::Triangles) => None,
                Checked::Valid(Mode::TriangleStrip) => Some(true),
                Checked::Valid(Mode::TriangleFan) => Some(false),
                _ => continue,
            };
            tb.vertices = (first + count) as u64;
            tb.offset = first as u64;
            // The primitive's vertex references: an index accessor, or 0..count.
            let (d, st, n, isz, ia) = match prim.indices {
                Some(ii) => {
                    let ii = ii.value();
                    let ia = root
                        .accessors
                        .get(ii)
                        .ok_or_else(|| gltf_err(format!("accessor {ii} does not exist")))?;
                    let isz = match ia.component_type {
                        Checked::Valid(c) if c.0 == ComponentType::U8 => 1,
                        Checked::Valid(c) if c.0 == ComponentType::U16 => 2,
                        Checked::Valid(c) if c.0 == ComponentType::U32 => 4,
                        _ => return Err(gltf_err(format!("index accessor {ii} is not unsigned"))),
                    };
                    if !matches!(ia.type_, Checked::Valid(Type::Scalar)) {
                        return Err(gltf_err(format!("index accessor {ii} is not SCALAR")));
                    }
                    let (d, st, n) = accessor_bytes(root, ii, isz, &buffers)?;
                    (d, st, n, isz, ii)
                }
                None => (&[][..], 0, count, 12, ai),
            };
            index_budget = index_budget.checked_sub(n * isz).ok_or_else(|| {
                gltf_err(format!(
                    "the primitives re-read their indices (accessor {ia}) beyond the buffers' \
                     {buffer_bytes} bytes"
                ))
            })?;
            let index = |e: usize| -> (i64, Position) {
                let v = if d.is_empty() {
                    e as u64
                } else {
                    let r = &d[e * st..];
                    match isz {
                        1 => r[0] as u64,
                        2 => u16::from_le_bytes([r[0], r[1]]) as u64,
                        _ => u32::from_le_bytes([r[0], r[1], r[2], r[3]]) as u64,
                    }
                };
                let at = Position::Accessor {
                    accessor: ia,
                    element: e,
                };
                (v as i64, at)
            };
            match strip {
                Some(s) => {
                    tb.begin(s);
                    for e in 0..n {
                        let (v, at) = index(e);
                        tb.push(v, at)?;
                    }
                }
                None => {
                    for c in 0..n / 3 {
                        tb.begin(false);
                        for e in 3 * c..3 * c + 3 {
                            let (v, at) = index(e);
                            tb.push(v, at)?;
                        }
                    }
                }
            }
        }
    }
    if !any_position {
        return Err(ReadError::MissingProperty {
            element: "glTF mesh primitives".into(),
            property: "POSITION".into(),
        });
    }
    Ok((points, tb.tris))
}
