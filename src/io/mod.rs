//! Files and pictures: meshes as OBJ, shaded renders and overlays as PNG.

pub mod image;
pub mod obj;
pub mod overlay;
pub mod pickle;
pub mod ply;
