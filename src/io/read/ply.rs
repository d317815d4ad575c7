//! PLY: header, ascii and binary bodies, vertex and face elements.

use super::*;

// ---------------------------------------------------------------------------------------------
// PLY
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    pub(super) fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    pub(super) fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    pub(super) fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// Decodes one value; `b` holds at least `self.size()` bytes.
    #[inline(always)]
    pub(super) fn decode(self, b: &[u8], big: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => get!(i16, 2),
            Scalar::U16 => get!(u16, 2),
            Scalar::I32 => get!(i32, 4),
            Scalar::U32 => get!(u32, 4),
            Scalar::F32 => get!(f32, 4),
            Scalar::F64 => get!(f64, 8),
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
pub(super) struct Prop {
    pub(super) name: String,
    pub(super) kind: PropKind,
}

impl Prop {
    /// Smallest encoded size in binary (a list with zero items).
    pub(super) fn min_size(&self) -> usize {
        match self.kind {
            PropKind::Scalar(s) => s.size(),
            PropKind::List { count, .. } => count.size(),
        }
    }
}

#[derive(Debug)]
pub(super) struct Element {
    pub(super) name: String,
    pub(super) count: u64,
    pub(super) props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Encoding {
    Ascii,
    BinLe,
    BinBe,
}

pub(super) struct Header {
    pub(super) encoding: Encoding,
    pub(super) elements: Vec<Element>,
    /// Byte offset of the first data byte.
    pub(super) data_start: usize,
    /// Number of header lines (data line numbers continue from here).
    pub(super) lines: u64,
}

pub(super) fn parse_ply_header(b: &[u8]) -> Result<Header, ReadError> {
    let mut pos = 0usize;
    let mut line = 0u64;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if pos >= b.len() {
            return Err(ReadError::Truncated {
                at: Position::Line(line + 1),
                expected: "more PLY header lines ending with `end_header`".into(),
            });
        }
        let end = b[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map_or(b.len(), |i| pos + i);
        let raw = &b[pos..end];
        pos = (end + 1).min(b.len());
        line += 1;
        let at = Position::Line(line);
        let text = line_str(raw, line)?;
        let text = text.strip_suffix('\r').unwrap_or(text);
        if line == 1 {
            if text.trim_end() != "ply" {
                return Err(syntax(at, "a PLY file must start with a `ply` line"));
            }
            continue;
        }
        let mut toks = text.split_ascii_whitespace();
        let Some(key) = toks.next() else { continue };
        match key {
            "comment" | "obj_info" => {}
            "format" => {
                let name = toks.next().unwrap_or("");
                encoding = Some(match name {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::BinLe,
                    "binary_big_endian" => Encoding::BinBe,
                    _ => {
                        return Err(ReadError::UnsupportedPlyFormat {
                            name: clip(name),
                            line,
                        });
                    }
                });
            }
            "element" => {
                let (Some(name), Some(count)) = (toks.next(), toks.next()) else {
                    return Err(syntax(at, "expected `element <name> <count>`"));
                };
                let count = count.parse::<u64>().map_err(|_| {
                    syntax(
                        at,
                        format!(
                            "element count `{}` is not a non-negative integer",
                            clip(count)
                        ),
                    )
                })?;
                // Names reach error messages: clipped (no real name is 40 characters long,
                // and a clipped one ends in `…`, so it matches none of ours).
                elements.push(Element {
                    name: clip(name),
                    count,
                    props: Vec::new(),
                });
            }
            "property" => {
                let Some(el) = elements.last_mut() else {
                    return Err(syntax(at, "`property` before any `element`"));
                };
                let ty = toks.next().unwrap_or("");
                let kind = if ty == "list" {
                    let ct = toks.next().unwrap_or("");
                    let it = toks.next().unwrap_or("");
                    let count =
                        Scalar::parse(ct).ok_or_else(|| ReadError::UnknownPropertyType {
                            name: clip(ct),
                            line,
                        })?;
                    let item = Scalar::parse(it).ok_or_else(|| ReadError::UnknownPropertyType {
                        name: clip(it),
                        line,
                    })?;
                    if count.is_float() {
                        return Err(syntax(at, "a list count type must be an integer type"));
                    }
                    PropKind::List { count, item }
                } else {
                    PropKind::Scalar(Scalar::parse(ty).ok_or_else(|| {
                        ReadError::UnknownPropertyType {
                            name: clip(ty),
                            line,
                        }
                    })?)
                };
                let Some(name) = toks.next() else {
                    return Err(syntax(at, "property without a name"));
                };
                el.props.push(Prop {
                    name: clip(name),
                    kind,
                });
            }
            "end_header" => break,
            other => {
                return Err(syntax(
                    at,
                    format!("unknown PLY header keyword `{}`", clip(other)),
                ));
            }
        }
    }
    let encoding = encoding
        .ok_or_else(|| syntax(Position::Line(line), "the PLY header has no `format` line"))?;
    Ok(Header {
        encoding,
        elements,
        data_start: pos,
        lines: line,
    })
}

#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Role {
    Skip,
    Vertex { x: usize, y: usize, z: usize },
    Faces { list: usize, strip: bool },
}

pub(super) fn find_list(el: &Element) -> Option<usize> {
    let is_list = |p: &Prop| matches!(p.kind, PropKind::List { .. });
    el.props
        .iter()
        .position(|p| is_list(p) && (p.name == "vertex_indices" || p.name == "vertex_index"))
        .or_else(|| el.props.iter().position(is_list))
}

/// Reads the vertex positions and (when `faces`) the triangles of a PLY file.
pub(super) fn read_ply(b: &[u8], faces: bool) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ReadError> {
    let h = parse_ply_header(b)?;
    let vi = h
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| ReadError::MissingElement {
            name: "vertex".into(),
        })?;
    let vel = &h.elements[vi];
    let find = |n: &str| {
        vel.props
            .iter()
            .position(|p| p.name == n && matches!(p.kind, PropKind::Scalar(_)))
            .ok_or_else(|| ReadError::MissingProperty {
                element: "vertex".into(),
                property: n.into(),
            })
    };
    let vrole = Role::Vertex {
        x: find("x")?,
        y: find("y")?,
        z: find("z")?,
    };

    let mut st = PlyState {
        b,
        pos: h.data_start,
        line: h.lines,
        last_line: if h.encoding == Encoding::Ascii {
            let rest = &b[h.data_start..];
            h.lines
                + rest.iter().filter(|&&c| c == b'\n').count() as u64
                + u64::from(rest.last().is_some_and(|&c| c != b'\n'))
        } else {
            0
        },
        big: h.encoding == Encoding::BinBe,
        points: Vec::new(),
        tb: TriBuilder::new(vel.count),
    };
    for (i, el) in h.elements.iter().enumerate() {
        let role = if i == vi {
            vrole
        } else if faces && (el.name == "face" || el.name == "tristrips") {
            match find_list(el) {
                Some(list) => Role::Faces {
                    list,
                    strip: el.name == "tristrips",
                },
                None => Role::Skip,
            }
        } else {
            Role::Skip
        };
        if !faces && i > vi {
            break;
        }
        match h.encoding {
            Encoding::Ascii => st.ascii_element(el, role)?,
            _ => st.binary_element(el, role)?,
        }
    }
    Ok((st.points, st.tb.tris))
}

pub(super) struct PlyState<'a> {
    pub(super) b: &'a [u8],
    pub(super) pos: usize,
    /// Last line consumed (ascii).
    pub(super) line: u64,
    /// Number of the file's last line (ascii).
    pub(super) last_line: u64,
    pub(super) big: bool,
    pub(super) points: Vec<DVec3>,
    pub(super) tb: TriBuilder,
}

impl<'a> PlyState<'a> {
    pub(super) fn check_point(&self, p: DVec3, at: Position) -> Result<(), ReadError> {
        if p.is_finite() {
            Ok(())
        } else {
            Err(ReadError::NonFinite {
                index: self.points.len(),
                at: Some(at),
            })
        }
    }

    // ---- binary ----

    pub(super) fn binary_element(&mut self, el: &Element, role: Role) -> Result<(), ReadError> {
        if el.count == 0 || el.props.is_empty() {
            return Ok(());
        }
        let min: usize = el.props.iter().map(Prop::min_size).sum();
        let remaining = (self.b.len() - self.pos) as u64;
        let fits = remaining / min as u64;
        if el.count > fits {
            return Err(ReadError::HeaderCountTooLarge {
                element: el.name.clone(),
                declared: el.count,
                fits,
                at: Position::Offset(self.pos as u64),
                end: Position::Offset(self.b.len() as u64),
            });
        }
        let n = el.count as usize; // fits in memory: n * min <= remaining
        let fixed = el
            .props
            .iter()
            .all(|p| matches!(p.kind, PropKind::Scalar(_)));
        match role {
            Role::Skip if fixed => {
                self.pos += n * min;
                Ok(())
            }
            Role::Vertex { x, y, z } if fixed => {
                self.binary_vertices_fixed(el, n, min, [x, y, z]);
                // A non-finite point is reported with its offset.
                if let Some(i) = self.points.iter().position(|p| !p.is_finite()) {
                    let rec = self.pos + i * min;
                    let off = [x, y, z]
                        .iter()
                        .map(|&k| prop_offset(el, k))
                        .zip(self.points[i].to_array())
                        .find(|(_, v)| !v.is_finite())
                        .map_or(0, |(o, _)| o);
                    self.points.truncate(i);
                    return Err(ReadError::NonFinite {
                        index: i,
                        at: Some(Position::Offset((rec + off) as u64)),
                    });
                }
                self.pos += n * min;
                Ok(())
            }
            _ => {
                if matches!(role, Role::Vertex { .. }) {
                    self.points.reserve(n);
                }
                for r in 0..n {
                    self.binary_record(el, role, r)?;
                }
                Ok(())
            }
        }
    }

    /// Tight loop for vertex records made of scalars only (the common case).
    pub(super) fn binary_vertices_fixed(
        &mut self,
        el: &Element,
        n: usize,
        rs: usize,
        xyz: [usize; 3],
    ) {
        let data = &self.b[self.pos..self.pos + n * rs];
        let ty = |k: usize| match el.props[k].kind {
            PropKind::Scalar(s) => s,
            PropKind::List { .. } => unreachable!("fixed records have scalars only"),
        };
        let (tx, ty_, tz) = (ty(xyz[0]), ty(xyz[1]), ty(xyz[2]));
        let (ox, oy, oz) = (
            prop_offset(el, xyz[0]),
            prop_offset(el, xyz[1]),
            prop_offset(el, xyz[2]),
        );
        let big = self.big;
        self.points.reserve_exact(n);
        if tx == Scalar::F32 && ty_ == Scalar::F32 && tz == Scalar::F32 {
            let f = |r: &[u8], o: usize| {
                let a = [r[o], r[o + 1], r[o + 2], r[o + 3]];
                (if big {
                    f32::from_be_bytes(a)
                } else {
                    f32::from_le_bytes(a)
                }) as f64
            };
            self.points.extend(
                data.chunks_exact(rs)
                    .map(|r| DVec3::new(f(r, ox), f(r, oy), f(r, oz))),
            );
        } else {
            self.points.extend(data.chunks_exact(rs).map(|r| {
                DVec3::new(
                    tx.decode(&r[ox..], big),
                    ty_.decode(&r[oy..], big),
                    tz.decode(&r[oz..], big),
                )
            }));
        }
    }

    pub(super) fn take(
        &mut self,
        n: usize,
        what: impl FnOnce() -> String,
    ) -> Result<&'a [u8], ReadError> {
        if self.b.len() - self.pos < n {
            return Err(ReadError::Truncated {
                at: Position::Offset(self.b.len() as u64),
                expected: what(),
            });
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub(super) fn binary_record(
        &mut self,
        el: &Element,
        role: Role,
        r: usize,
    ) -> Result<(), ReadError> {
        let big = self.big;
        let start = self.pos;
        let mut xyz = [0.0f64; 3];
        for (k, p) in el.props.iter().enumerate() {
            let what = || {
                format!(
                    "property `{}` of `{}` record {r} (of {})",
                    p.name, el.name, el.count
                )
            };
            match p.kind {
                PropKind::Scalar(s) => {
                    let v = s.decode(self.take(s.size(), what)?, big);
                    if let Role::Vertex { x, y, z } = role {
                        if k == x {
                            xyz[0] = v
                        } else if k == y {
                            xyz[1] = v
                        } else if k == z {
                            xyz[2] = v
                        }
                    }
                }
                PropKind::List { count, item } => {
                    let cpos = self.pos;
                    let c = count.decode(self.take(count.size(), what)?, big);
                    if c < 0.0 {
                        return Err(syntax(
                            Position::Offset(cpos as u64),
                            format!("negative list length {c} in `{}` record {r}", el.name),
                        ));
                    }
                    let c = c as usize; // <= u32::MAX
                    let bytes = c.saturating_mul(item.size());
                    let ipos = self.pos;
                    let data = self.take(bytes, || {
                        format!(
                            "{c} list items of `{}` record {r} (of {})",
                            el.name, el.count
                        )
                    })?;
                    if let Role::Faces { list, strip } = role {
                        if list == k {
                            self.tb.begin(strip);
                            for (j, ib) in data.chunks_exact(item.size()).enumerate() {
                                let v = item.decode(ib, big);
                                let at = Position::Offset((ipos + j * item.size()) as u64);
                                if v.fract() != 0.0 {
                                    return Err(syntax(
                                        at,
                                        format!("vertex index {v} is not an integer"),
                                    ));
                                }
                                self.tb.push(v as i64, at)?;
                            }
                        }
                    }
                }
            }
        }
        if matches!(role, Role::Vertex { .. }) {
            let p = DVec3::from_array(xyz);
            self.check_point(p, Position::Offset(start as u64))?;
            self.points.push(p);
        }
        Ok(())
    }

    // ---- ascii ----

    /// Next non-blank line: (line number, text).
    pub(super) fn next_line(&mut self) -> Result<Option<(u64, &'a str)>, ReadError> {
        while self.pos < self.b.len() {
            let end = self.b[self.pos..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(self.b.len(), |i| self.pos + i);
            let raw = &self.b[self.pos..end];
            self.pos = (end + 1).min(self.b.len());
            self.line += 1;
            let t = trim_ascii(raw);
            if !t.is_empty() {
                return Ok(Some((self.line, line_str(t, self.line)?)));
            }
        }
        Ok(None)
    }

    pub(super) fn ascii_element(&mut self, el: &Element, role: Role) -> Result<(), ReadError> {
        if el.count == 0 || el.props.is_empty() {
            return Ok(());
        }
        let fits = self.last_line - self.line;
        if el.count > fits {
            return Err(ReadError::HeaderCountTooLarge {
                element: el.name.clone(),
                declared: el.count,
                fits,
                at: Position::Line(self.line + 1),
                end: Position::Line(self.last_line),
            });
        }
        let n = el.count as usize;
        if matches!(role, Role::Vertex { .. }) {
            self.points.reserve(n);
        }
        for r in 0..n {
            let Some((ln, text)) = self.next_line()? else {
                return Err(ReadError::Truncated {
                    at: Position::Line(self.line + 1),
                    expected: format!(
                        "{} more `{}` records (header declares {})",
                        n - r,
                        el.name,
                        el.count
                    ),
                });
            };
            let at = Position::Line(ln);
            let mut toks = text.split_ascii_whitespace();
            let mut xyz = [0.0f64; 3];
            for (k, p) in el.props.iter().enumerate() {
                let mut next = |what: &dyn Fn() -> String| {
                    toks.next().ok_or_else(|| {
                        syntax(
                            at,
                            format!("`{}` record {r} ends before {}", el.name, what()),
                        )
                    })
                };
                match p.kind {
                    PropKind::Scalar(s) => {
                        let tok = next(&|| format!("property `{}`", p.name))?;
                        if let Role::Vertex { x, y, z } = role {
                            if k == x || k == y || k == z {
                                // A `float` value is rounded to f32 as a binary file would store it.
                                let v = if s == Scalar::F32 {
                                    tok.parse::<f32>().map(f64::from).map_err(|_| {
                                        syntax(
                                            at,
                                            format!("`{}` is not a number ({})", clip(tok), p.name),
                                        )
                                    })?
                                } else {
                                    parse_f64(tok, at, &p.name)?
                                };
                                xyz[if k == x {
                                    0
                                } else if k == y {
                                    1
                                } else {
                                    2
                                }] = v;
                                continue;
                            }
                        }
                        parse_ascii_scalar(tok, s, at, &p.name)?;
                    }
                    PropKind::List { count, item } => {
                        let tok = next(&|| format!("the length of list `{}`", p.name))?;
                        let c = parse_ascii_scalar(tok, count, at, &p.name)?;
                        if c < 0.0 {
                            return Err(syntax(at, format!("negative list length {c}")));
                        }
                        let is_faces = matches!(role, Role::Faces { list, .. } if list == k);
                        if let Role::Faces { strip, .. } = role {
                            if is_faces {
                                self.tb.begin(strip);
                            }
                        }
                        for _ in 0..c as u64 {
                            let tok = next(&|| format!("all {c} items of list `{}`", p.name))?;
                            let v = parse_ascii_scalar(tok, item, at, &p.name)?;
                            if is_faces {
                                if v.fract() != 0.0 {
                                    return Err(syntax(
                                        at,
                                        format!("vertex index {v} is not an integer"),
                                    ));
                                }
                                self.tb.push(v as i64, at)?;
                            }
                        }
                    }
                }
            }
            if let Some(extra) = toks.next() {
                return Err(syntax(
                    at,
                    format!(
                        "unexpected extra value `{}` in `{}` record {r}",
                        clip(extra),
                        el.name
                    ),
                ));
            }
            if matches!(role, Role::Vertex { .. }) {
                let p = DVec3::from_array(xyz);
                self.check_point(p, at)?;
                self.points.push(p);
            }
        }
        Ok(())
    }
}

pub(super) fn prop_offset(el: &Element, k: usize) -> usize {
    el.props[..k].iter().map(Prop::min_size).sum()
}

pub(super) fn parse_ascii_scalar(
    tok: &str,
    s: Scalar,
    at: Position,
    name: &str,
) -> Result<f64, ReadError> {
    if s.is_float() {
        return parse_f64(tok, at, name);
    }
    let v = tok.parse::<i64>().map_err(|_| {
        syntax(
            at,
            format!("`{}` is not an integer (property `{name}`)", clip(tok)),
        )
    })?;
    Ok(v as f64)
}
