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
//! One module per reader ([`ply`], [`obj`], [`xyz`], [`gltf`](self::gltf)), beside format
//! detection ([`detect`]), cloud validation ([`validate`]), the errors ([`error`]) and what
//! the readers share ([`text`]: line and number parsing, the triangle builder).
//!
//! Every error says what is wrong and where ([`Position`]: line for text, byte offset for binary
//! PLY, accessor/element for glTF). [`ReadError::kind`] gives a stable snake_case code.

use std::borrow::Cow;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use glam::DVec3;
use serde::{Deserialize, Serialize};

mod detect;
mod error;
mod gltf;
mod obj;
mod ply;
#[cfg(test)]
mod tests;
mod text;
mod validate;
mod xyz;

use self::gltf::read_gltf;
pub use detect::detect_format;
use error::syntax;
pub use error::{Position, ReadError, DEGENERACY_TOLERANCE};
use obj::read_obj;
use ply::read_ply;
use text::*;
pub use validate::validate_cloud;
use xyz::{read_xyz, xyz_tokens};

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

// ---------------------------------------------------------------------------------------------
// Public functions
// ---------------------------------------------------------------------------------------------

/// Reads a point cloud and validates it ([`validate_cloud`]). With `format = None` the format is
/// detected from the content ([`detect_format`]). Returns the cloud and the format used.
pub fn read_cloud(bytes: &[u8], format: Option<Format>) -> Result<(Cloud, Format), ReadError> {
    read_cloud_impl(bytes, format, None)
}

/// Reads a point cloud from a file: the extension (`ply obj xyz csv txt glb gltf`) picks the
/// format, else the content does. glTF buffers with relative URIs are read from the file's
/// directory.
pub fn read_cloud_path(path: &Path) -> Result<(Cloud, Format), ReadError> {
    let (bytes, hint, base) = file_input(path)?;
    read_cloud_impl(&bytes, hint, base)
}

/// [`read_surface`] of a file, the format and glTF buffers found as by [`read_cloud_path`].
pub fn read_surface_path(path: &Path) -> Result<(MeshData, Format), ReadError> {
    let (bytes, hint, base) = file_input(path)?;
    read_surface_impl(&bytes, hint, base)
}

/// A file's bytes, the format its extension names and the folder its relative URIs start in.
type FileInput<'a> = (Vec<u8>, Option<Format>, Option<&'a Path>);

fn file_input(path: &Path) -> Result<FileInput<'_>, ReadError> {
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
    Ok((bytes, hint, base))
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
    if format == Format::Xyz {
        return Err(ReadError::NoFaces { format });
    }
    let (mesh, format) = read_surface_impl(bytes, Some(format), None)?;
    if mesh.triangles.is_empty() {
        return Err(ReadError::NoFaces { format });
    }
    Ok(mesh)
}

/// Reads an upload as it is: its points and, where the file has them, its faces (PLY `face` /
/// `tristrips`, OBJ `f`, glTF triangle primitives; empty for XYZ and for files without any).
/// Points are checked for finiteness only: a file with faces is sampled
/// ([`crate::io::sample`]) before it is validated as a cloud, a file without is validated as
/// it is ([`validate_cloud`]).
pub fn read_surface(bytes: &[u8], format: Option<Format>) -> Result<(MeshData, Format), ReadError> {
    read_surface_impl(bytes, format, None)
}

fn read_surface_impl(
    bytes: &[u8],
    format: Option<Format>,
    base: Option<&Path>,
) -> Result<(MeshData, Format), ReadError> {
    let format = match format {
        Some(f) => f,
        None => detect_format(bytes).ok_or(ReadError::UnknownFormat)?,
    };
    let (points, triangles) = match format {
        Format::Ply => read_ply(bytes, true)?,
        Format::Obj => read_obj(bytes, true)?,
        Format::Gltf => read_gltf(bytes, base, true)?,
        Format::Xyz => (read_xyz(bytes)?, Vec::new()),
    };
    Ok((MeshData { points, triangles }, format))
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
