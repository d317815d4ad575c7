//! Where a reader failed and why: [`Position`] and [`ReadError`] with its stable codes.

use super::*;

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

pub(super) fn at_opt(p: &Option<Position>) -> String {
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

pub(super) fn syntax(at: Position, message: impl Into<String>) -> ReadError {
    ReadError::Syntax {
        at,
        message: message.into(),
    }
}
