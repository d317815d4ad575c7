//! Bytes in, bytes out: point-cloud readers and mesh/report writers.
pub mod read;
pub mod sample;
pub mod write;
