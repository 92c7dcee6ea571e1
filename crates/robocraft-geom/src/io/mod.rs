//! File formats: `.npy`, `.ply`, and atomic writes.

pub mod atomic;
pub mod npy;
pub mod ply;

pub use atomic::write_atomic;
pub use npy::{read_npy, write_npy, NpyArray};
pub use ply::{read_ply, write_ply, PlyCloud, PlyEncoding};
