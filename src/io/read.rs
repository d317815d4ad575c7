//! Point-cloud and mesh readers (SPEC §6 "In").
//!
//! Formats:
//! * **PLY** — our own parser: `ascii`, `binary_little_endian`, `binary_big_endian`; any
//!   element/property layout; every scalar type (`char uchar short ushort int uint float double`
//!   and `int8 … float64`); list properties; `comment`/`obj_info` lines. Vertices come from the
//!   scalar properties `x`, `y`, `z` of the element `vertex` (any position, any numeric type);
//!   other properties and elements are ignored. Faces (for [`read_mesh`]) come from the element
//!   `face` (list `vertex_indices`, `vertex_index`, or else its first list) or `tristrips`
//!   (list `vertex_indices` with `-1` restarts). [`read_cloud`] stops after the `vertex` element,
//!   so damage in later elements is not noticed there.
//! * **OBJ** — `v x y z [w] [r g b]` lines; `f a/b/c …` (1-based, negative = relative) only for
//!   [`read_mesh`]; all other lines ignored.
//! * **XYZ/CSV** — `x y z` per line separated by whitespace, `,` or `;`; extra columns ignored;
//!   `#` starts a comment; blank lines ignored; one optional header line at the top (a line in
//!   which no token is a number, e.g. `x,y,z`, or a line with fewer than three tokens, e.g. a
//!   point count) is skipped.
//! * **glTF / GLB** — the `POSITION` accessors (float32 VEC3, not sparse) of all primitives of
//!   all meshes, concatenated, **raw: node transforms are not applied**. Buffers must live in the
//!   GLB binary chunk or in `data:` URIs; other URIs are an error
//!   ([`ReadError::ExternalReference`]) except through [`read_cloud_path`], which resolves them
//!   relative to the file's directory.
//!
//! Memory follows the real input size: no buffer is ever reserved from a header count beyond what
//! the remaining bytes can hold, and a header that declares more records than the data can hold
//! is rejected before any allocation ([`ReadError::HeaderCountTooLarge`]). In glTF, primitives that share
//! a `POSITION` accessor read it once, and neither aliased accessors nor re-read index
//! accessors can yield more points or indices than the buffers' bytes hold.
//!
//! Every error says what is wrong and where ([`Position`]: line for text, byte offset for binary
//! PLY, accessor/element for glTF). [`ReadError::kind`] gives a stable snake_case code.

use std::borrow::Cow;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use glam::DVec3;
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------------
// Public types
// ---------------------------------------------------------------------------------------------

/// An input format. Serialized lowercase: `"ply"`, `"obj"`, `"xyz"`, `"gltf"` (glTF JSON and GLB
/// are the same variant; `"glb"` is accepted when deserializing). [`FromStr`] accepts
/// `ply obj xyz csv txt glb gltf` (case-insensitive, an optional leading dot).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Ply,
    Obj,
    #[serde(alias = "csv")]
    Xyz,
    #[serde(alias = "glb")]
    Gltf,
}

impl Format {
    /// The lowercase name used in serialization.
    pub fn as_str(self) -> &'static str {
        match self {
            Format::Ply => "ply",
            Format::Obj => "obj",
            Format::Xyz => "xyz",
            Format::Gltf => "gltf",
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Format {
    type Err = ReadError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().trim_start_matches('.').to_ascii_lowercase();
        match t.as_str() {
            "ply" => Ok(Format::Ply),
            "obj" => Ok(Format::Obj),
            "xyz" | "csv" | "txt" => Ok(Format::Xyz),
            "glb" | "gltf" => Ok(Format::Gltf),
            _ => Err(ReadError::UnknownFormatName {
                name: s.to_string(),
            }),
        }
    }
}

/// A point cloud: positions only.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Cloud {
    pub points: Vec<DVec3>,
}

/// A mesh file read with its faces (for ground-truth comparisons): triangles (fans of polygons,
/// tristrips with -1 restarts decoded, degenerate triangles — two equal indices — dropped).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshData {
    pub points: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
}

/// Where in the input something is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Position {
    /// 1-based line number (text formats and PLY headers).
    Line(u64),
    /// 0-based byte offset from the start of the file (binary PLY).
    Offset(u64),
    /// glTF accessor index and element within it.
    Accessor { accessor: usize, element: usize },
}

impl fmt::Display for Position {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Position::Line(l) => write!(f, "line {l}"),
            Position::Offset(o) => write!(f, "byte offset {o}"),
            Position::Accessor { accessor, element } => {
                write!(f, "accessor {accessor}, element {element}")
            }
        }
    }
}

fn at_opt(p: &Option<Position>) -> String {
    match p {
        Some(p) => format!(" at {p}"),
        None => String::new(),
    }
}

/// Relative tolerance of the degeneracy checks in [`validate_cloud`]: a cloud is collinear
/// (coplanar) when every point lies within `DEGENERACY_TOLERANCE × bbox diagonal` of a line
/// (plane).
pub const DEGENERACY_TOLERANCE: f64 = 1e-9;

/// Why an input could not be read. Display messages are meant for a CLI user; [`ReadError::kind`]
/// is a stable machine code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    #[error("unrecognised file format: expected PLY, OBJ, XYZ/CSV text, or glTF/GLB")]
    UnknownFormat,

    #[error("unknown format name `{name}`: expected one of ply, obj, xyz, csv, glb, gltf")]
    UnknownFormatName { name: String },

    #[error("file is truncated at {at}: expected {expected}")]
    Truncated { at: Position, expected: String },

    /// The header declares more records than the rest of the file can hold (binary: at the
    /// smallest record size; ascii: one record per line). `at` is where the element's data
    /// starts, `end` where the file ends (byte offset or last line).
    #[error(
        "PLY header declares {declared} `{element}` records, but the data from {at} to the end of \
         the file ({end}) can hold at most {fits}: the file is truncated or its header is wrong"
    )]
    HeaderCountTooLarge {
        element: String,
        declared: u64,
        fits: u64,
        at: Position,
        end: Position,
    },

    #[error("unsupported PLY format `{name}` on line {line}: expected ascii, binary_little_endian or binary_big_endian")]
    UnsupportedPlyFormat { name: String, line: u64 },

    #[error("unknown PLY property type `{name}` on line {line}")]
    UnknownPropertyType { name: String, line: u64 },

    #[error("syntax error at {at}: {message}")]
    Syntax { at: Position, message: String },

    #[error("the file has no `{name}` element")]
    MissingElement { name: String },

    #[error("`{element}` has no `{property}` property")]
    MissingProperty { element: String, property: String },

    #[error("vertex index {index} at {at} is out of range: the file has {vertices} vertices")]
    IndexOutOfRange {
        index: i64,
        vertices: u64,
        at: Position,
    },

    #[error("point {index} has a NaN or infinite coordinate{}", at_opt(.at))]
    NonFinite { index: usize, at: Option<Position> },

    #[error("the cloud has only {distinct} distinct point(s); at least 4 are needed")]
    TooFewDistinctPoints { distinct: usize },

    #[error("all points lie on one line (within 1e-9 of the bounding-box diagonal)")]
    Collinear,

    #[error("all points lie in one plane (within 1e-9 of the bounding-box diagonal)")]
    Coplanar,

    #[error("the {format} file has no faces")]
    NoFaces { format: Format },

    #[error("glTF buffer URI `{uri}` refers to an external file; only GLB binary chunks and data: URIs are accepted")]
    ExternalReference { uri: String },

    #[error("invalid glTF: {0}")]
    Gltf(String),

    #[error("cannot read `{path}`: {message}")]
    Io { path: String, message: String },
}

impl ReadError {
    /// A stable snake_case code for this error (used as the problem type by the HTTP layer).
    pub fn kind(&self) -> &'static str {
        match self {
            ReadError::UnknownFormat => "unknown_format",
            ReadError::UnknownFormatName { .. } => "unknown_format_name",
            ReadError::Truncated { .. } => "truncated",
            ReadError::HeaderCountTooLarge { .. } => "header_count_too_large",
            ReadError::UnsupportedPlyFormat { .. } => "unsupported_ply_format",
            ReadError::UnknownPropertyType { .. } => "unknown_property_type",
            ReadError::Syntax { .. } => "syntax",
            ReadError::MissingElement { .. } => "missing_element",
            ReadError::MissingProperty { .. } => "missing_property",
            ReadError::IndexOutOfRange { .. } => "index_out_of_range",
            ReadError::NonFinite { .. } => "non_finite",
            ReadError::TooFewDistinctPoints { .. } => "too_few_distinct_points",
            ReadError::Collinear => "collinear",
            ReadError::Coplanar => "coplanar",
            ReadError::NoFaces { .. } => "no_faces",
            ReadError::ExternalReference { .. } => "external_reference",
            ReadError::Gltf(_) => "gltf",
            ReadError::Io { .. } => "io",
        }
    }

    /// Where the problem is, when the error knows.
    pub fn position(&self) -> Option<Position> {
        match self {
            ReadError::Truncated { at, .. }
            | ReadError::HeaderCountTooLarge { at, .. }
            | ReadError::Syntax { at, .. }
            | ReadError::IndexOutOfRange { at, .. } => Some(*at),
            ReadError::NonFinite { at, .. } => *at,
            ReadError::UnsupportedPlyFormat { line, .. }
            | ReadError::UnknownPropertyType { line, .. } => Some(Position::Line(*line)),
            _ => None,
        }
    }
}

fn syntax(at: Position, message: impl Into<String>) -> ReadError {
    ReadError::Syntax {
        at,
        message: message.into(),
    }
}

// ---------------------------------------------------------------------------------------------
// Public functions
// ---------------------------------------------------------------------------------------------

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

/// Reads a point cloud and validates it ([`validate_cloud`]). With `format = None` the format is
/// detected from the content ([`detect_format`]). Returns the cloud and the format used.
pub fn read_cloud(bytes: &[u8], format: Option<Format>) -> Result<(Cloud, Format), ReadError> {
    read_cloud_impl(bytes, format, None)
}

/// Reads a point cloud from a file: the extension (`ply obj xyz csv txt glb gltf`) picks the
/// format, else the content does. glTF buffers with relative URIs are read from the file's
/// directory.
pub fn read_cloud_path(path: &Path) -> Result<(Cloud, Format), ReadError> {
    let bytes = std::fs::read(path).map_err(|e| ReadError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let hint = path
        .extension()
        .and_then(|e| e.to_str())
        .and_then(|e| e.parse::<Format>().ok());
    let base = path.parent().map(|p| {
        if p.as_os_str().is_empty() {
            Path::new(".")
        } else {
            p
        }
    });
    read_cloud_impl(&bytes, hint, base)
}

/// Reads a mesh with its faces: PLY `face`/`tristrips`, OBJ `f`, glTF primitives (triangles,
/// strips and fans; points and lines skipped). Points are checked for finiteness but the cloud
/// is not otherwise validated. A file without any (non-degenerate) triangle is
/// [`ReadError::NoFaces`].
pub fn read_mesh(bytes: &[u8], format: Option<Format>) -> Result<MeshData, ReadError> {
    let format = match format {
        Some(f) => f,
        None => detect_format(bytes).ok_or(ReadError::UnknownFormat)?,
    };
    let (points, triangles) = match format {
        Format::Ply => read_ply(bytes, true)?,
        Format::Obj => read_obj(bytes, true)?,
        Format::Gltf => read_gltf(bytes, None, true)?,
        Format::Xyz => return Err(ReadError::NoFaces { format }),
    };
    if triangles.is_empty() {
        return Err(ReadError::NoFaces { format });
    }
    Ok(MeshData { points, triangles })
}

/// Checks that a cloud can be reconstructed: every coordinate finite, at least 4 distinct points,
/// not all on one line, not all in one plane. The line/plane tolerance is
/// [`DEGENERACY_TOLERANCE`] (1e-9) times the bounding-box diagonal; the line is the one through the
/// first point and the point farthest from it, the plane also passes through the point farthest
/// from that line. O(n), no allocation.
pub fn validate_cloud(points: &[DVec3]) -> Result<(), ReadError> {
    let Some(&p0) = points.first() else {
        return Err(ReadError::TooFewDistinctPoints { distinct: 0 });
    };
    // One pass: finiteness, bounding box, farthest point from p0 (plain loops: memory-bound).
    let (mut lo, mut hi) = (p0, p0);
    let (mut p1, mut best) = (p0, -1.0);
    for (i, p) in points.iter().enumerate() {
        if !p.is_finite() {
            return Err(ReadError::NonFinite { index: i, at: None });
        }
        lo = lo.min(*p);
        hi = hi.max(*p);
        let d = p.distance_squared(p0);
        if d > best {
            (p1, best) = (*p, d);
        }
    }
    let mut distinct: [DVec3; 4] = [DVec3::ZERO; 4];
    let mut nd = 0usize;
    for p in points {
        if !distinct[..nd].contains(p) {
            distinct[nd] = *p;
            nd += 1;
            if nd == 4 {
                break;
            }
        }
    }
    if nd < 4 {
        return Err(ReadError::TooFewDistinctPoints { distinct: nd });
    }
    let tol = DEGENERACY_TOLERANCE * (hi - lo).length();
    let u = (p1 - p0).normalize_or_zero();
    let (mut p2, mut best) = (p0, -1.0);
    for p in points {
        let d = (*p - p0).cross(u).length_squared();
        if d > best {
            (p2, best) = (*p, d);
        }
    }
    if best.sqrt() <= tol {
        return Err(ReadError::Collinear);
    }
    let n = (p1 - p0).cross(p2 - p0).normalize_or_zero();
    let mut plane_max = 0.0f64;
    for p in points {
        plane_max = plane_max.max((*p - p0).dot(n).abs());
    }
    if plane_max <= tol {
        return Err(ReadError::Coplanar);
    }
    Ok(())
}

fn read_cloud_impl(
    bytes: &[u8],
    format: Option<Format>,
    base: Option<&Path>,
) -> Result<(Cloud, Format), ReadError> {
    let format = match format {
        Some(f) => f,
        None => detect_format(bytes).ok_or(ReadError::UnknownFormat)?,
    };
    let points = match format {
        Format::Ply => read_ply(bytes, false)?.0,
        Format::Obj => read_obj(bytes, false)?.0,
        Format::Xyz => read_xyz(bytes)?,
        Format::Gltf => read_gltf(bytes, base, false)?.0,
    };
    validate_cloud(&points)?;
    Ok((Cloud { points }, format))
}

// ---------------------------------------------------------------------------------------------
// Small helpers
// ---------------------------------------------------------------------------------------------

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

fn trim_ascii(mut b: &[u8]) -> &[u8] {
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

fn line_str(raw: &[u8], line: u64) -> Result<&str, ReadError> {
    std::str::from_utf8(raw)
        .map_err(|_| syntax(Position::Line(line), "line is not valid UTF-8 text"))
}

fn parse_f64(tok: &str, at: Position, what: &str) -> Result<f64, ReadError> {
    tok.parse::<f64>()
        .map_err(|_| syntax(at, format!("`{}` is not a number ({what})", clip(tok))))
}

fn clip(s: &str) -> String {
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
fn clip_message(s: &str) -> String {
    if s.len() <= 256 {
        return s.to_string();
    }
    format!("{}…", &s[..s.floor_char_boundary(256)])
}

/// Turns index lists into triangles: polygon fans or strips with `-1` restarts; drops
/// degenerate triangles; checks every index against the vertex count.
struct TriBuilder {
    strip: bool,
    vertices: u64,
    offset: u64,
    n: usize,
    first: u32,
    a: u32,
    b: u32,
    tris: Vec<[u32; 3]>,
}

impl TriBuilder {
    fn new(vertices: u64) -> Self {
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
    fn begin(&mut self, strip: bool) {
        self.strip = strip;
        self.n = 0;
    }
    fn push(&mut self, idx: i64, at: Position) -> Result<(), ReadError> {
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

// ---------------------------------------------------------------------------------------------
// PLY
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Scalar {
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
    fn parse(s: &str) -> Option<Self> {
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
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// Decodes one value; `b` holds at least `self.size()` bytes.
    #[inline(always)]
    fn decode(self, b: &[u8], big: bool) -> f64 {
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
enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Prop {
    name: String,
    kind: PropKind,
}

impl Prop {
    /// Smallest encoded size in binary (a list with zero items).
    fn min_size(&self) -> usize {
        match self.kind {
            PropKind::Scalar(s) => s.size(),
            PropKind::List { count, .. } => count.size(),
        }
    }
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Encoding {
    Ascii,
    BinLe,
    BinBe,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the first data byte.
    data_start: usize,
    /// Number of header lines (data line numbers continue from here).
    lines: u64,
}

fn parse_ply_header(b: &[u8]) -> Result<Header, ReadError> {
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
enum Role {
    Skip,
    Vertex { x: usize, y: usize, z: usize },
    Faces { list: usize, strip: bool },
}

fn find_list(el: &Element) -> Option<usize> {
    let is_list = |p: &Prop| matches!(p.kind, PropKind::List { .. });
    el.props
        .iter()
        .position(|p| is_list(p) && (p.name == "vertex_indices" || p.name == "vertex_index"))
        .or_else(|| el.props.iter().position(is_list))
}

/// Reads the vertex positions and (when `faces`) the triangles of a PLY file.
fn read_ply(b: &[u8], faces: bool) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ReadError> {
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

struct PlyState<'a> {
    b: &'a [u8],
    pos: usize,
    /// Last line consumed (ascii).
    line: u64,
    /// Number of the file's last line (ascii).
    last_line: u64,
    big: bool,
    points: Vec<DVec3>,
    tb: TriBuilder,
}

impl<'a> PlyState<'a> {
    fn check_point(&self, p: DVec3, at: Position) -> Result<(), ReadError> {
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

    fn binary_element(&mut self, el: &Element, role: Role) -> Result<(), ReadError> {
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
    fn binary_vertices_fixed(&mut self, el: &Element, n: usize, rs: usize, xyz: [usize; 3]) {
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

    fn take(&mut self, n: usize, what: impl FnOnce() -> String) -> Result<&'a [u8], ReadError> {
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

    fn binary_record(&mut self, el: &Element, role: Role, r: usize) -> Result<(), ReadError> {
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
    fn next_line(&mut self) -> Result<Option<(u64, &'a str)>, ReadError> {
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

    fn ascii_element(&mut self, el: &Element, role: Role) -> Result<(), ReadError> {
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

fn prop_offset(el: &Element, k: usize) -> usize {
    el.props[..k].iter().map(Prop::min_size).sum()
}

fn parse_ascii_scalar(tok: &str, s: Scalar, at: Position, name: &str) -> Result<f64, ReadError> {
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

// ---------------------------------------------------------------------------------------------
// OBJ
// ---------------------------------------------------------------------------------------------

fn read_obj(b: &[u8], faces: bool) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ReadError> {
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

// ---------------------------------------------------------------------------------------------
// XYZ / CSV
// ---------------------------------------------------------------------------------------------

fn xyz_tokens(s: &str) -> impl Iterator<Item = &str> {
    s.split(|c: char| c.is_ascii_whitespace() || c == ',' || c == ';')
        .filter(|t| !t.is_empty())
}

fn read_xyz(b: &[u8]) -> Result<Vec<DVec3>, ReadError> {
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

// ---------------------------------------------------------------------------------------------
// glTF / GLB
// ---------------------------------------------------------------------------------------------

fn gltf_err(m: impl Into<String>) -> ReadError {
    ReadError::Gltf(m.into())
}

fn base64_decode(s: &str) -> Result<Vec<u8>, ReadError> {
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
fn accessor_bytes<'b>(
    root: &gltf::json::Root,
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

fn read_gltf(
    bytes: &[u8],
    base: Option<&Path>,
    faces: bool,
) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ReadError> {
    use gltf::json::accessor::{ComponentType, Type};
    use gltf::json::mesh::{Mode, Semantic};
    use gltf::json::validation::Checked;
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
    let g = gltf::Gltf::from_slice_without_validation(bytes)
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

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;
    use std::time::Instant;

    const DATA: &str = "../shared/data";
    const FIXTURES: &str = "tests/fixtures/read";

    fn data(name: &str) -> Vec<u8> {
        std::fs::read(format!("{DATA}/{name}")).expect("test data file")
    }

    fn cloud(name: &str) -> (Cloud, Format) {
        read_cloud(&data(name), None).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    /// Deterministic pseudo-random f32-representable points (xorshift).
    fn gen_points(n: usize, seed: u64) -> Vec<DVec3> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut r = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32 as f64
        };
        (0..n)
            .map(|_| DVec3::new(r(), r(), (r() * 3.0) as f32 as f64))
            .collect()
    }

    #[derive(Clone, Copy, Debug)]
    enum Enc {
        Ascii,
        Le,
        Be,
    }

    fn put(out: &mut Vec<u8>, ty: &str, v: f64, enc: Enc) {
        macro_rules! bin {
            ($t:ty) => {{
                let x = v as $t;
                match enc {
                    Enc::Le => out.extend_from_slice(&x.to_le_bytes()),
                    Enc::Be => out.extend_from_slice(&x.to_be_bytes()),
                    Enc::Ascii => out.extend_from_slice(format!("{x} ").as_bytes()),
                }
            }};
        }
        match ty {
            "char" | "int8" => bin!(i8),
            "uchar" | "uint8" => bin!(u8),
            "short" | "int16" => bin!(i16),
            "ushort" | "uint16" => bin!(u16),
            "int" | "int32" => bin!(i32),
            "uint" | "uint32" => bin!(u32),
            "float" | "float32" => bin!(f32),
            "double" | "float64" => bin!(f64),
            _ => panic!("type {ty}"),
        }
    }

    /// Writes a PLY. `vprops`: (name, type) where type is a scalar type or `list <ct> <it>`.
    /// Vertex properties other than x, y, z get the value 7 (lists: two items 1, 2).
    fn make_ply(
        enc: Enc,
        vprops: &[(&str, &str)],
        pts: &[DVec3],
        face_elem: &str,
        faces: &[Vec<i64>],
    ) -> Vec<u8> {
        let fmt = match enc {
            Enc::Ascii => "ascii",
            Enc::Le => "binary_little_endian",
            Enc::Be => "binary_big_endian",
        };
        let mut h = format!("ply\nformat {fmt} 1.0\ncomment made by a test\nobj_info nothing\n");
        h += &format!("element vertex {}\n", pts.len());
        for (n, t) in vprops {
            h += &format!("property {t} {n}\n");
        }
        if !faces.is_empty() {
            h += &format!(
                "element {face_elem} {}\nproperty list uchar int vertex_indices\n",
                faces.len()
            );
            h += "property float quality\n";
        }
        h += "end_header\n";
        let mut out = h.into_bytes();
        let nl = |out: &mut Vec<u8>| {
            if let Enc::Ascii = enc {
                out.pop();
                out.push(b'\n');
            }
        };
        for p in pts {
            for (n, t) in vprops {
                match *n {
                    "x" => put(&mut out, t, p.x, enc),
                    "y" => put(&mut out, t, p.y, enc),
                    "z" => put(&mut out, t, p.z, enc),
                    _ if t.starts_with("list") => {
                        let w: Vec<&str> = t.split(' ').collect();
                        put(&mut out, w[1], 2.0, enc);
                        put(&mut out, w[2], 1.0, enc);
                        put(&mut out, w[2], 2.0, enc);
                    }
                    _ => put(&mut out, t, 7.0, enc),
                }
            }
            nl(&mut out);
        }
        for f in faces {
            put(&mut out, "uchar", f.len() as f64, enc);
            for &i in f {
                put(&mut out, "int", i as f64, enc);
            }
            put(&mut out, "float", 0.5, enc);
            nl(&mut out);
        }
        out
    }

    const XYZ_FLOAT: &[(&str, &str)] = &[("x", "float"), ("y", "float"), ("z", "float")];

    fn tetra() -> Vec<DVec3> {
        vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z]
    }

    /// Undirected edge -> number of triangles using it.
    fn edge_uses(tris: &[[u32; 3]]) -> HashMap<(u32, u32), u32> {
        let mut m = HashMap::new();
        for t in tris {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *m.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        m
    }

    // ---- real data ----

    #[test]
    fn igea_50k_binary_ply_has_50000_points() {
        let (c, f) = cloud("igea-50k.ply");
        assert_eq!(f, Format::Ply);
        assert_eq!(c.points.len(), 50_000);
        let (lo, hi) = c
            .points
            .iter()
            .fold((DVec3::MAX, DVec3::MIN), |(l, h), p| (l.min(*p), h.max(*p)));
        assert!((hi - lo).length() > 0.1 && (hi - lo).length() < 100.0);
    }

    #[test]
    fn every_50k_ply_cloud_reads_with_its_documented_size() {
        for (name, n) in [
            ("bunny-50k.ply", 50_000),
            ("rocker-arm-50k.ply", 50_000),
            ("spot-50k.ply", 50_000),
            ("igea-50k-hole.ply", 50_000 - 1_014),
            ("igea-50k-noise1pct.ply", 50_500),
        ] {
            let (c, f) = cloud(name);
            assert_eq!((f, c.points.len()), (Format::Ply, n), "{name}");
        }
    }

    #[test]
    fn spot_xyz_is_the_same_cloud_as_spot_ply_up_to_text_rounding() {
        let (x, fx) = cloud("spot-50k.xyz");
        let (p, _) = cloud("spot-50k.ply");
        assert_eq!(fx, Format::Xyz);
        assert_eq!(x.points.len(), p.points.len());
        for (a, b) in x.points.iter().zip(&p.points) {
            assert!((*a - *b).abs().max_element() <= 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn igea_tristrips_decode_to_a_closed_mesh_with_134345_vertices() {
        let m = read_mesh(&data("igea.ply"), None).unwrap();
        assert_eq!(m.points.len(), 134_345);
        assert!(m.triangles.len() > 200_000);
        let uses = edge_uses(&m.triangles);
        let bad = uses.values().filter(|&&u| u != 2).count();
        assert_eq!(bad, 0, "edges not in exactly two triangles");
        // Euler characteristic of a closed genus-0 surface (every vertex used).
        let (v, e, f) = (
            m.points.len() as i64,
            uses.len() as i64,
            m.triangles.len() as i64,
        );
        assert_eq!(v - e + f, 2);
        // Strip parity decoded right: consistently oriented (each directed edge once).
        let mut directed = std::collections::HashSet::new();
        for t in &m.triangles {
            for k in 0..3 {
                assert!(
                    directed.insert((t[k], t[(k + 1) % 3])),
                    "orientation flips at {t:?}"
                );
            }
        }
    }

    #[test]
    fn igea_mesh_reads_as_a_cloud_of_its_vertices() {
        let (c, _) = cloud("igea.ply");
        assert_eq!(c.points.len(), 134_345);
    }

    #[test]
    fn obj_models_read_as_clouds_and_as_meshes() {
        for name in ["spot.obj", "stanford-bunny.obj", "rocker-arm.obj"] {
            let bytes = data(name);
            assert_eq!(detect_format(&bytes), Some(Format::Obj), "{name}");
            let (c, _) = read_cloud(&bytes, None).unwrap();
            let m = read_mesh(&bytes, None).unwrap();
            assert_eq!(c.points, m.points, "{name}");
            assert!(!m.triangles.is_empty());
        }
        let m = read_mesh(&data("spot.obj"), Some(Format::Obj)).unwrap();
        assert!(
            edge_uses(&m.triangles).values().all(|&u| u == 2),
            "spot is closed"
        );
    }

    #[test]
    fn read_cloud_path_uses_extension_then_content() {
        let (c, f) = read_cloud_path(Path::new(&format!("{DATA}/spot-50k.xyz"))).unwrap();
        assert_eq!((f, c.points.len()), (Format::Xyz, 50_000));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cloud.dat"); // unknown extension: content decides
        std::fs::write(&p, data("igea-50k.ply")).unwrap();
        assert_eq!(read_cloud_path(&p).unwrap().1, Format::Ply);
        let e = read_cloud_path(&dir.path().join("missing.ply")).unwrap_err();
        assert_eq!(e.kind(), "io");
    }

    // ---- round trips ----

    #[test]
    fn ascii_binary_le_and_be_round_trip_float_xyz() {
        let pts = gen_points(1000, 1);
        for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
            let b = make_ply(enc, XYZ_FLOAT, &pts, "face", &[]);
            let (c, f) = read_cloud(&b, None).unwrap();
            assert_eq!(f, Format::Ply);
            assert_eq!(c.points, pts, "{enc:?}");
        }
    }

    #[test]
    fn any_property_layout_and_scalar_type_round_trips_in_all_encodings() {
        let pts = gen_points(300, 2);
        let ipts: Vec<DVec3> = pts.iter().map(|p| (*p * 100.0).round()).collect();
        let layouts: &[(&[(&str, &str)], bool)] = &[
            (
                &[
                    ("flags", "uchar"),
                    ("x", "double"),
                    ("nx", "float32"),
                    ("y", "float"),
                    ("s", "short"),
                    ("z", "float64"),
                ],
                false,
            ),
            (
                &[
                    ("z", "float"),
                    ("u", "ushort"),
                    ("y", "float"),
                    ("c", "char"),
                    ("x", "float"),
                    ("w", "uint"),
                ],
                false,
            ),
            (
                &[
                    ("x", "int"),
                    ("y", "int16"),
                    ("z", "int32"),
                    ("k", "int8"),
                    ("q", "uint8"),
                    ("r", "uint16"),
                    ("t", "uint32"),
                ],
                true,
            ),
            (
                &[
                    ("x", "float"),
                    ("extra", "list uchar float"),
                    ("y", "double"),
                    ("z", "float"),
                ],
                false,
            ),
            (
                &[
                    ("ids", "list int uint"),
                    ("x", "double"),
                    ("y", "double"),
                    ("z", "double"),
                ],
                false,
            ),
        ];
        for (layout, ints) in layouts {
            let src = if *ints { &ipts } else { &pts };
            for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
                let b = make_ply(enc, layout, src, "face", &[]);
                let (c, _) = read_cloud(&b, Some(Format::Ply))
                    .unwrap_or_else(|e| panic!("{layout:?} {enc:?}: {e}"));
                assert_eq!(&c.points, src, "{layout:?} {enc:?}");
            }
        }
    }

    #[test]
    fn ply_faces_are_fan_triangulated_in_all_encodings() {
        let pts = vec![
            DVec3::ZERO,
            DVec3::X,
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::Y,
            DVec3::Z,
        ];
        let faces = vec![
            vec![0, 1, 2, 3],
            vec![0, 1, 4],
            vec![1, 2, 4],
            vec![4, 4, 2],
        ];
        for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
            let b = make_ply(enc, XYZ_FLOAT, &pts, "face", &faces);
            let m = read_mesh(&b, None).unwrap();
            assert_eq!(m.points, pts);
            assert_eq!(
                m.triangles,
                vec![[0, 1, 2], [0, 2, 3], [0, 1, 4], [1, 2, 4]],
                "{enc:?}"
            );
            // read_cloud ignores faces
            assert_eq!(read_cloud(&b, None).unwrap().0.points, pts);
        }
    }

    #[test]
    fn tristrips_restart_at_minus_one_alternate_winding_and_drop_degenerates() {
        let pts = gen_points(8, 3);
        let strips = vec![vec![0, 1, 2, 3, -1, 4, 5, 6, 6, 7]];
        for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
            let b = make_ply(enc, XYZ_FLOAT, &pts, "tristrips", &strips);
            let m = read_mesh(&b, None).unwrap();
            // 0 1 2 | 2 1 3 | restart | 4 5 6 | (5 6 6) dropped | (6 6 7) dropped
            assert_eq!(
                m.triangles,
                vec![[0, 1, 2], [2, 1, 3], [4, 5, 6]],
                "{enc:?}"
            );
        }
    }

    #[test]
    fn obj_vertices_with_w_and_colours_and_faces_with_slashes_and_negative_indices() {
        let obj = b"# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 0 1 0 0.5 0.2 0.1\nvn 0 0 1\nvt 0 0\n  v 0 0 1\n\
f 1/1/1 2/2/1 3//1\nf -4 -2 -1\nusemtl m\nf 2 3 4 1\nl 1 2\n";
        let (c, f) = read_cloud(obj, None).unwrap();
        assert_eq!(f, Format::Obj);
        assert_eq!(c.points, tetra());
        let m = read_mesh(obj, None).unwrap();
        assert_eq!(
            m.triangles,
            vec![[0, 1, 2], [0, 2, 3], [1, 2, 3], [1, 3, 0]]
        );
    }

    #[test]
    fn xyz_and_csv_with_separators_header_comments_and_extra_columns() {
        let pts = tetra();
        let csv = b"x,y,z,intensity\n0,0,0,5\n1;0;0;6\n\n# a comment\n0 , 1 , 0 , 7\n0\t0\t1 # trailing\r\n";
        let (c, f) = read_cloud(csv, None).unwrap();
        assert_eq!(f, Format::Xyz);
        assert_eq!(c.points, pts);
        let counted = b"4\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n";
        assert_eq!(read_cloud(counted, None).unwrap().0.points, pts);
        let b = "0 0 0\n1e0 0 0\n0 1 0\n0 0 1.0\n";
        assert_eq!(
            read_cloud(b.as_bytes(), Some(Format::Xyz))
                .unwrap()
                .0
                .points,
            pts
        );
    }

    /// A GLB with one mesh: positions (float VEC3) and u32 indices.
    fn make_glb(pts: &[DVec3], idx: &[u32]) -> Vec<u8> {
        let mut bin = Vec::new();
        for p in pts {
            for v in p.to_array() {
                bin.extend_from_slice(&(v as f32).to_le_bytes());
            }
        }
        let plen = bin.len();
        for i in idx {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        let json = format!(
            r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":{}}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{plen}}},{{"buffer":0,"byteOffset":{plen},"byteLength":{}}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":{},"type":"VEC3","min":[-10,-10,-10],"max":[10,10,10]}},
                         {{"bufferView":1,"componentType":5125,"count":{},"type":"SCALAR"}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}]}}"#,
            bin.len(),
            idx.len() * 4,
            pts.len(),
            idx.len()
        );
        let mut j = json.into_bytes();
        while !j.len().is_multiple_of(4) {
            j.push(b' ');
        }
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let mut out = b"glTF".to_vec();
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
        out.extend_from_slice(&(j.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&j);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
        out
    }

    const TETRA_FACES: [u32; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];

    #[test]
    fn glb_positions_and_indices_are_read() {
        let glb = make_glb(&tetra(), &TETRA_FACES);
        assert_eq!(detect_format(&glb), Some(Format::Gltf));
        let (c, f) = read_cloud(&glb, None).unwrap();
        assert_eq!((c.points, f), (tetra(), Format::Gltf));
        let m = read_mesh(&glb, None).unwrap();
        assert_eq!(
            m.triangles,
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
        );
    }

    fn gltf_json(uri: &str) -> Vec<u8> {
        format!(
            r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":48,"uri":"{uri}"}}],
            "bufferViews":[{{"buffer":0,"byteLength":48}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[0,0,0],"max":[1,1,1]}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}]}}"#
        )
        .into_bytes()
    }

    fn b64(bytes: &[u8]) -> String {
        const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for ch in bytes.chunks(3) {
            let n = ch
                .iter()
                .enumerate()
                .fold(0u32, |a, (i, &b)| a | (b as u32) << (16 - 8 * i));
            for k in 0..=ch.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            }
        }
        while !s.len().is_multiple_of(4) {
            s.push('=');
        }
        s
    }

    fn tetra_f32_bytes() -> Vec<u8> {
        tetra()
            .iter()
            .flat_map(|p| p.to_array())
            .flat_map(|v| (v as f32).to_le_bytes())
            .collect()
    }

    #[test]
    fn gltf_json_with_data_uri_is_read_and_external_uris_are_refused() {
        let uri = format!(
            "data:application/octet-stream;base64,{}",
            b64(&tetra_f32_bytes())
        );
        let j = gltf_json(&uri);
        assert_eq!(detect_format(&j), Some(Format::Gltf));
        assert_eq!(read_cloud(&j, None).unwrap().0.points, tetra());
        let e = read_cloud(&gltf_json("points.bin"), None).unwrap_err();
        assert_eq!(
            e,
            ReadError::ExternalReference {
                uri: "points.bin".into()
            }
        );
        // ... but a file on disk may use a buffer beside it.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("points.bin"), tetra_f32_bytes()).unwrap();
        std::fs::write(dir.path().join("m.gltf"), gltf_json("points.bin")).unwrap();
        assert_eq!(
            read_cloud_path(&dir.path().join("m.gltf"))
                .unwrap()
                .0
                .points,
            tetra()
        );
    }

    // ---- detection ----

    #[test]
    fn format_is_detected_from_content() {
        assert_eq!(detect_format(b"ply\nformat ascii 1.0\n"), Some(Format::Ply));
        assert_eq!(
            detect_format(b"ply\r\nformat ascii 1.0\r\n"),
            Some(Format::Ply)
        );
        assert_eq!(detect_format(b"# c\nv 1 2 3\n"), Some(Format::Obj));
        assert_eq!(detect_format(b"1 2 3\n4 5 6\n"), Some(Format::Xyz));
        assert_eq!(detect_format(b"X;Y;Z\n1;2;3\n"), Some(Format::Xyz));
        assert_eq!(
            detect_format(b"  {\"asset\":{\"version\":\"2.0\"}}"),
            Some(Format::Gltf)
        );
        assert_eq!(detect_format(b"{\"foo\":1}"), None);
        assert_eq!(detect_format(b"hello\nworld\n"), None);
        assert_eq!(detect_format(b"\x00\xff\x13binary"), None);
        assert_eq!(detect_format(b""), None);
    }

    #[test]
    fn format_names_parse_and_serialize_lowercase() {
        for (s, f) in [
            ("ply", Format::Ply),
            ("OBJ", Format::Obj),
            ("xyz", Format::Xyz),
            ("csv", Format::Xyz),
            ("glb", Format::Gltf),
            (".gltf", Format::Gltf),
        ] {
            assert_eq!(s.parse::<Format>().unwrap(), f);
        }
        assert_eq!(serde_json::to_string(&Format::Gltf).unwrap(), "\"gltf\"");
        assert_eq!(serde_json::to_string(&Format::Xyz).unwrap(), "\"xyz\"");
        assert_eq!(
            serde_json::from_str::<Format>("\"glb\"").unwrap(),
            Format::Gltf
        );
        let e = "stl".parse::<Format>().unwrap_err();
        assert_eq!(e.kind(), "unknown_format_name");
    }

    // ---- errors ----

    fn ply_header(fmt: &str, n: u64, body: &str) -> String {
        format!("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n{body}end_header\n")
    }

    #[test]
    fn unknown_format_for_unrecognised_bytes() {
        assert_eq!(
            read_cloud(b"\x00\x01\x02 not a cloud", None).unwrap_err(),
            ReadError::UnknownFormat
        );
    }

    #[test]
    fn missing_end_header_is_truncated_at_the_line_after_the_header() {
        let e = read_cloud(b"ply\nformat ascii 1.0\nelement vertex 3\n", None).unwrap_err();
        assert_eq!(e.kind(), "truncated");
        assert_eq!(e.position(), Some(Position::Line(4)));
    }

    #[test]
    fn truncated_face_list_reports_the_offset_where_data_ran_out() {
        let mut b = make_ply(
            Enc::Le,
            XYZ_FLOAT,
            &tetra(),
            "face",
            &[vec![0, 1, 2], vec![0, 1, 3]],
        );
        let len = b.len();
        b.truncate(len - 6); // into the second face's index list
        let e = read_mesh(&b, None).unwrap_err();
        match &e {
            ReadError::Truncated { at, expected } => {
                assert_eq!(*at, Position::Offset((len - 6) as u64));
                assert!(expected.contains("face"), "{expected}");
            }
            e => panic!("{e:?}"),
        }
        // read_cloud stops after the vertices
        assert!(read_cloud(&b, None).is_ok());
    }

    #[test]
    fn truncated_binary_fixture_names_the_declared_count_and_where_data_ends() {
        // 4 vertices declared (12 bytes each), 2.5 present.
        let b = std::fs::read(format!("{FIXTURES}/truncated-vertices.ply")).unwrap();
        let header_len = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let e = read_cloud(&b, None).unwrap_err();
        assert_eq!(
            e,
            ReadError::HeaderCountTooLarge {
                element: "vertex".into(),
                declared: 4,
                fits: 2,
                at: Position::Offset(header_len as u64),
                end: Position::Offset(b.len() as u64),
            }
        );
        let msg = e.to_string();
        assert!(
            msg.contains("declares 4") && msg.contains(&format!("byte offset {header_len}")),
            "{msg}"
        );
        assert!(msg.contains(&format!("byte offset {}", b.len())), "{msg}");
    }

    #[test]
    fn truncated_ascii_fixture_reports_the_line() {
        // 4 vertices declared, 3 lines present, the last one cut short.
        let b = std::fs::read(format!("{FIXTURES}/truncated-ascii.ply")).unwrap();
        let e = read_cloud(&b, None).unwrap_err();
        assert_eq!(e.kind(), "header_count_too_large", "{e}");
        let b2 = [&b[..], b"\n\n"].concat(); // enough lines, still too few records
        let e = read_cloud(&b2, None).unwrap_err();
        assert_eq!(e.kind(), "syntax", "{e}");
        assert_eq!(e.position(), Some(Position::Line(10)));
    }

    #[test]
    fn header_claiming_2_pow_40_vertices_over_100_bytes_fails_fast_without_allocating() {
        for fmt in ["binary_little_endian", "binary_big_endian", "ascii"] {
            let mut b = ply_header(fmt, 1 << 40, "").into_bytes();
            b.resize(b.len() + 100, b'1');
            let t = Instant::now();
            let e = read_cloud(&b, None).unwrap_err();
            assert!(t.elapsed().as_millis() < 50);
            match e {
                ReadError::HeaderCountTooLarge { declared, fits, .. } => {
                    assert_eq!(declared, 1 << 40);
                    assert!(fits <= 100);
                }
                e => panic!("{e:?}"),
            }
        }
        // a huge face list length fails the same way
        let mut b = make_ply(Enc::Le, XYZ_FLOAT, &tetra(), "face", &[vec![0, 1, 2]]);
        let pos = b.windows(4).position(|w| w == b"list").unwrap();
        b.splice(pos..pos + 10, b"list uint ".iter().copied());
        let n = b.len();
        // replace the face record: count u32 = 0xFFFFFFFF
        b.truncate(n - (1 + 12 + 4));
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        b.extend_from_slice(&[0; 16]);
        assert_eq!(read_mesh(&b, None).unwrap_err().kind(), "truncated");
    }

    #[test]
    fn unsupported_ply_format_names_the_format_and_line() {
        let e =
            read_cloud(b"ply\nformat binary_middle_endian 1.0\nend_header\n", None).unwrap_err();
        assert_eq!(
            e,
            ReadError::UnsupportedPlyFormat {
                name: "binary_middle_endian".into(),
                line: 2
            }
        );
    }

    #[test]
    fn unknown_property_type_names_the_type_and_line() {
        let b = b"ply\nformat ascii 1.0\ncomment c\nelement vertex 1\nproperty float128 x\nend_header\n";
        let e = read_cloud(b, None).unwrap_err();
        assert_eq!(
            e,
            ReadError::UnknownPropertyType {
                name: "float128".into(),
                line: 5
            }
        );
        let b = b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar quad vertex_indices\nend_header\n";
        assert_eq!(
            read_cloud(b, None).unwrap_err().position(),
            Some(Position::Line(4))
        );
    }

    #[test]
    fn syntax_errors_report_their_line() {
        let e = read_cloud(b"1 2 3\n4 5 6\n1 2 abc\n", None).unwrap_err();
        assert_eq!(e.kind(), "syntax");
        assert_eq!(e.position(), Some(Position::Line(3)));
        assert!(e.to_string().contains("`abc` is not a number"), "{e}");
        let e = read_cloud(b"v 0 0 0\nv 1 0\n", None).unwrap_err();
        assert_eq!(e.position(), Some(Position::Line(2)));
        let mut p = ply_header("ascii", 2, "");
        let l = p.lines().count() as u64;
        p += "0 0 0\n1 2.5.3 0\n";
        let e = read_cloud(p.as_bytes(), None).unwrap_err();
        assert_eq!(
            (e.kind(), e.position()),
            ("syntax", Some(Position::Line(l + 2)))
        );
        let mut p = ply_header("ascii", 1, "");
        p += "0 0 0 9\n";
        assert_eq!(read_cloud(p.as_bytes(), None).unwrap_err().kind(), "syntax");
        let e = read_cloud(
            b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n",
            None,
        )
        .unwrap_err();
        assert_eq!(
            (e.kind(), e.position()),
            ("syntax", Some(Position::Line(3)))
        );
        let e = read_cloud(b"ply\nformat ascii 1.0\nbogus line\nend_header\n", None).unwrap_err();
        assert_eq!(
            (e.kind(), e.position()),
            ("syntax", Some(Position::Line(3)))
        );
    }

    #[test]
    fn missing_vertex_element_or_coordinate_property_is_named() {
        let b = b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n";
        assert_eq!(
            read_cloud(b, None).unwrap_err(),
            ReadError::MissingElement {
                name: "vertex".into()
            }
        );
        let b = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n";
        assert_eq!(
            read_cloud(b, None).unwrap_err(),
            ReadError::MissingProperty {
                element: "vertex".into(),
                property: "z".into()
            }
        );
    }

    #[test]
    fn out_of_range_face_indices_report_line_or_offset() {
        let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n";
        let e = read_mesh(obj, None).unwrap_err();
        assert_eq!(
            e,
            ReadError::IndexOutOfRange {
                index: 9,
                vertices: 3,
                at: Position::Line(5)
            }
        );
        let e = read_mesh(b"v 0 0 0\nf -1 -2 -3\n", None).unwrap_err();
        assert_eq!(
            (e.kind(), e.position()),
            ("index_out_of_range", Some(Position::Line(2)))
        );
        let b = make_ply(Enc::Le, XYZ_FLOAT, &tetra(), "face", &[vec![0, 1, 7]]);
        let e = read_mesh(&b, None).unwrap_err();
        // the bad index is the last 4-byte int before the 4-byte quality float
        assert_eq!(
            e,
            ReadError::IndexOutOfRange {
                index: 7,
                vertices: 4,
                at: Position::Offset((b.len() - 8) as u64)
            }
        );
        let b = make_ply(Enc::Ascii, XYZ_FLOAT, &tetra(), "face", &[vec![0, -1, 2]]);
        assert_eq!(
            read_mesh(&b, None).unwrap_err().kind(),
            "index_out_of_range"
        );
    }

    #[test]
    fn non_finite_coordinates_report_point_and_position() {
        let e = read_cloud(b"0 0 0\n1 0 0\n0 1 0\n0 0 nan\n", None).unwrap_err();
        assert_eq!(
            e,
            ReadError::NonFinite {
                index: 3,
                at: Some(Position::Line(4))
            }
        );
        let e = read_cloud(b"v 0 0 0\nv inf 0 0\n", None).unwrap_err();
        assert_eq!(
            e,
            ReadError::NonFinite {
                index: 1,
                at: Some(Position::Line(2))
            }
        );
        let mut pts = tetra();
        pts[2].y = f64::INFINITY;
        for enc in [Enc::Le, Enc::Be] {
            let b = make_ply(enc, XYZ_FLOAT, &pts, "face", &[]);
            let hl = b.len() - 48;
            let e = read_cloud(&b, None).unwrap_err();
            assert_eq!(
                e,
                ReadError::NonFinite {
                    index: 2,
                    at: Some(Position::Offset((hl + 24 + 4) as u64))
                }
            );
        }
        let b = make_ply(
            Enc::Le,
            &[
                ("x", "double"),
                ("l", "list uchar int"),
                ("y", "float"),
                ("z", "float"),
            ],
            &pts,
            "face",
            &[],
        );
        assert_eq!(read_cloud(&b, None).unwrap_err().kind(), "non_finite");
        let b = make_ply(Enc::Ascii, XYZ_FLOAT, &pts, "face", &[]);
        let lines = b.split(|&c| c == b'\n').count() as u64 - 1;
        assert_eq!(
            read_cloud(&b, None).unwrap_err(),
            ReadError::NonFinite {
                index: 2,
                at: Some(Position::Line(lines - 1))
            }
        );
        assert_eq!(
            validate_cloud(&[DVec3::ZERO, DVec3::NAN]).unwrap_err(),
            ReadError::NonFinite { index: 1, at: None }
        );
    }

    #[test]
    fn fewer_than_four_distinct_points_is_an_error() {
        let pts: Vec<DVec3> = (0..10)
            .map(|i| [DVec3::ZERO, DVec3::X, DVec3::Y][i % 3])
            .collect();
        assert_eq!(
            validate_cloud(&pts).unwrap_err(),
            ReadError::TooFewDistinctPoints { distinct: 3 }
        );
        assert_eq!(
            validate_cloud(&[]).unwrap_err(),
            ReadError::TooFewDistinctPoints { distinct: 0 }
        );
        let e = read_cloud(b"1 1 1\n1 1 1\n-0 0 0\n0 0 0\n", None).unwrap_err();
        assert_eq!(e, ReadError::TooFewDistinctPoints { distinct: 2 });
    }

    #[test]
    fn collinear_and_coplanar_clouds_are_rejected_with_a_scale_relative_tolerance() {
        for scale in [1e-6, 1.0, 1e6] {
            let line: Vec<DVec3> = (0..50)
                .map(|i| DVec3::new(1.0, 2.0, 3.0) * i as f64 * scale)
                .collect();
            assert_eq!(
                validate_cloud(&line).unwrap_err(),
                ReadError::Collinear,
                "{scale}"
            );
            let plane: Vec<DVec3> = (0..50)
                .map(|i| DVec3::new((i % 7) as f64, (i / 7) as f64, 0.5 * (i % 7) as f64) * scale)
                .collect();
            assert_eq!(
                validate_cloud(&plane).unwrap_err(),
                ReadError::Coplanar,
                "{scale}"
            );
            let mut solid = plane.clone();
            solid.push(DVec3::new(0.0, 0.0, 1e-6) * scale); // 1e-7 relative off the plane
            assert!(validate_cloud(&solid).is_ok(), "{scale}");
        }
        let e = read_cloud(b"0 0 0\n1 1 1\n2 2 2\n3 3 3\n", None).unwrap_err();
        assert_eq!(e.kind(), "collinear");
    }

    #[test]
    fn meshes_without_faces_are_reported() {
        let b = make_ply(Enc::Le, XYZ_FLOAT, &tetra(), "face", &[]);
        assert_eq!(
            read_mesh(&b, None).unwrap_err(),
            ReadError::NoFaces {
                format: Format::Ply
            }
        );
        assert_eq!(
            read_mesh(b"0 0 0\n1 0 0\n", None).unwrap_err(),
            ReadError::NoFaces {
                format: Format::Xyz
            }
        );
    }

    #[test]
    fn invalid_gltf_is_reported() {
        assert_eq!(
            read_cloud(br#"{"asset": 5}"#, Some(Format::Gltf))
                .unwrap_err()
                .kind(),
            "gltf"
        );
        let mut glb = make_glb(&tetra(), &TETRA_FACES);
        glb[8..12].copy_from_slice(&4u32.to_le_bytes()); // total length < header
        assert_eq!(read_cloud(&glb, None).unwrap_err().kind(), "gltf");
        let glb = make_glb(&tetra(), &TETRA_FACES);
        assert_eq!(
            read_cloud(&glb[..glb.len() - 8], None).unwrap_err().kind(),
            "truncated"
        );
        assert_eq!(
            read_cloud(b"glTF\x02", None).unwrap_err().kind(),
            "truncated"
        );
        let e = read_mesh(&make_glb(&tetra(), &[0, 1, 9]), None).unwrap_err();
        assert_eq!(
            e.position(),
            Some(Position::Accessor {
                accessor: 1,
                element: 2
            })
        );
    }

    #[test]
    fn error_kinds_are_distinct_snake_case_and_messages_name_positions() {
        let errs = [
            ReadError::UnknownFormat,
            ReadError::UnknownFormatName { name: "x".into() },
            ReadError::Truncated {
                at: Position::Offset(3),
                expected: "x".into(),
            },
            ReadError::HeaderCountTooLarge {
                element: "vertex".into(),
                declared: 9,
                fits: 1,
                at: Position::Offset(5),
                end: Position::Offset(20),
            },
            ReadError::UnsupportedPlyFormat {
                name: "x".into(),
                line: 2,
            },
            ReadError::UnknownPropertyType {
                name: "x".into(),
                line: 2,
            },
            ReadError::Syntax {
                at: Position::Line(7),
                message: "m".into(),
            },
            ReadError::MissingElement {
                name: "vertex".into(),
            },
            ReadError::MissingProperty {
                element: "vertex".into(),
                property: "z".into(),
            },
            ReadError::IndexOutOfRange {
                index: 1,
                vertices: 1,
                at: Position::Line(1),
            },
            ReadError::NonFinite {
                index: 1,
                at: Some(Position::Line(12)),
            },
            ReadError::TooFewDistinctPoints { distinct: 1 },
            ReadError::Collinear,
            ReadError::Coplanar,
            ReadError::NoFaces {
                format: Format::Xyz,
            },
            ReadError::ExternalReference { uri: "a".into() },
            ReadError::Gltf("x".into()),
            ReadError::Io {
                path: "p".into(),
                message: "m".into(),
            },
        ];
        let kinds: std::collections::HashSet<_> = errs.iter().map(|e| e.kind()).collect();
        assert_eq!(kinds.len(), errs.len());
        for e in &errs {
            assert!(e.kind().chars().all(|c| c.is_ascii_lowercase() || c == '_'));
            if let Some(p) = e.position() {
                assert!(e.to_string().contains(&p.to_string()), "{e}");
            }
        }
        assert_eq!(
            ReadError::NonFinite {
                index: 1,
                at: Some(Position::Line(12))
            }
            .to_string(),
            "point 1 has a NaN or infinite coordinate at line 12"
        );
    }

    // ---- performance ----

    #[test]
    fn one_million_point_binary_ply_parses_well_under_a_second() {
        let pts = gen_points(1_000_000, 9);
        let b = make_ply(Enc::Le, XYZ_FLOAT, &pts, "face", &[]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.ply");
        std::fs::write(&path, &b).unwrap();
        let mut best = f64::MAX;
        for _ in 0..3 {
            let t = Instant::now();
            let (c, _) = read_cloud(&b, None).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
            assert_eq!(c.points.len(), 1_000_000);
        }
        let t = Instant::now();
        let (c, _) = read_cloud_path(&path).unwrap();
        let with_file = t.elapsed().as_secs_f64();
        assert!(c.points == pts, "1M points differ");
        let mixed = make_ply(
            Enc::Be,
            &[
                ("nx", "float"),
                ("x", "double"),
                ("y", "double"),
                ("z", "double"),
                ("c", "uchar"),
            ],
            &pts,
            "face",
            &[],
        );
        let t = Instant::now();
        read_cloud(&mixed, None).unwrap();
        let general = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (c, _) = cloud("igea-50k.ply");
        let igea = t.elapsed().as_secs_f64();
        assert_eq!(c.points.len(), 50_000);
        eprintln!(
            "1M float LE PLY: read_cloud {:.1} ms (best of 3), read_cloud_path {:.1} ms; \
             1M BE double+extras {:.1} ms; igea-50k incl. file read {:.2} ms",
            best * 1e3,
            with_file * 1e3,
            general * 1e3,
            igea * 1e3
        );
        assert!(best < 0.5 && with_file < 1.0);
    }

    #[test]
    fn one_million_point_ascii_ply_and_xyz_parse_times() {
        let pts = gen_points(1_000_000, 10);
        let b = make_ply(Enc::Ascii, XYZ_FLOAT, &pts, "face", &[]);
        let t = Instant::now();
        assert_eq!(read_cloud(&b, None).unwrap().0.points.len(), 1_000_000);
        let ply = t.elapsed().as_secs_f64();
        let x: String = pts
            .iter()
            .map(|p| format!("{} {} {}\n", p.x, p.y, p.z))
            .collect();
        let t = Instant::now();
        assert_eq!(read_cloud(x.as_bytes(), None).unwrap().0.points, pts);
        let xyz = t.elapsed().as_secs_f64();
        eprintln!(
            "1M ascii PLY {:.0} ms, 1M xyz {:.0} ms",
            ply * 1e3,
            xyz * 1e3
        );
    }

    // ---- robustness ----

    mod fuzz {
        use super::super::*;
        use proptest::prelude::*;

        fn no_panic(b: &[u8]) {
            let _ = detect_format(b);
            for f in [
                None,
                Some(Format::Ply),
                Some(Format::Obj),
                Some(Format::Xyz),
                Some(Format::Gltf),
            ] {
                let _ = read_cloud(b, f);
                let _ = read_mesh(b, f);
            }
        }

        fn header_soup() -> impl Strategy<Value = Vec<u8>> {
            let line = prop_oneof![
                Just("format ascii 1.0".to_string()),
                Just("format binary_little_endian 1.0".to_string()),
                Just("format binary_big_endian 1.0".to_string()),
                (0u64..6).prop_map(|n| format!("element vertex {n}")),
                (0u64..4).prop_map(|n| format!("element face {n}")),
                (0u64..3).prop_map(|n| format!("element tristrips {n}")),
                Just("element vertex 1099511627776".to_string()),
                prop::sample::select(vec!["x", "y", "z", "nx", "vertex_indices"]).prop_flat_map(
                    |n| prop::sample::select(vec![
                        "char", "uchar", "short", "int", "uint", "float", "double"
                    ])
                    .prop_map(move |t| format!("property {t} {n}"))
                ),
                prop::sample::select(vec!["uchar", "int", "uint", "float"])
                    .prop_map(|t| format!("property list {t} int vertex_indices")),
                Just("comment x".to_string()),
            ];
            (
                prop::collection::vec(line, 0..10),
                prop::collection::vec(any::<u8>(), 0..200),
            )
                .prop_map(|(ls, tail)| {
                    let mut s = String::from("ply\n");
                    for l in ls {
                        s += &l;
                        s.push('\n');
                    }
                    s += "end_header\n";
                    let mut b = s.into_bytes();
                    b.extend(tail);
                    b
                })
        }

        fn text_soup() -> impl Strategy<Value = Vec<u8>> {
            prop::collection::vec(
                prop::sample::select(vec![
                    "v", "f", " ", "1", "-1", "0", "/", "nan", "1e309", ",", ";", "\n", "#", "x",
                    "2", "-3", "0.5", "\r",
                ]),
                0..80,
            )
            .prop_map(|t| t.concat().into_bytes())
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(2000))]
            #[test]
            fn arbitrary_bytes_never_panic(b in prop::collection::vec(any::<u8>(), 0..600)) {
                no_panic(&b);
            }

            #[test]
            fn arbitrary_ply_headers_with_random_data_never_panic(b in header_soup()) {
                no_panic(&b);
            }

            #[test]
            fn arbitrary_text_clouds_never_panic(b in text_soup()) {
                no_panic(&b);
            }

            #[test]
            fn arbitrary_glb_bodies_never_panic(tail in prop::collection::vec(any::<u8>(), 0..300), len in 0u32..400) {
                let mut b = b"glTF\x02\0\0\0".to_vec();
                b.extend_from_slice(&len.to_le_bytes());
                b.extend(tail);
                no_panic(&b);
            }

            #[test]
            fn corrupted_valid_files_never_panic(pos in 0usize..400, byte in any::<u8>(), cut in 0usize..400, which in 0usize..3) {
                let base = match which {
                    0 => super::make_glb(&super::tetra(), &super::TETRA_FACES),
                    1 => super::make_ply(super::Enc::Le, super::XYZ_FLOAT, &super::tetra(), "face", &[vec![0, 1, 2, 3]]),
                    _ => super::make_ply(super::Enc::Ascii, super::XYZ_FLOAT, &super::tetra(), "tristrips", &[vec![0, 1, 2, -1, 3]]),
                };
                let mut b = base.clone();
                let p = pos % b.len();
                b[p] = byte;
                no_panic(&b);
                no_panic(&base[..cut.min(base.len())]);
            }
        }
    }
}
