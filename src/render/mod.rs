//! Rendering and contact geometry. So far: signed distance, penetration loss and the
//! evaluation quantities (max depth, volume). The soft rasteriser (issue 6) is still to come.

pub mod penetration;
pub mod soft;
