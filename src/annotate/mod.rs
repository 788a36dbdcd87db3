//! The EPIC-Contact annotation pipeline (the paper's §3 and its supplementary), on the host in
//! f64 — none of it is numeric work for the GPU.
//!
//! Contact painting and transfer (§3.1–3.2; supp. "Annotating Hand Contact Regions",
//! "Bijective Contact Transfer"):
//!
//! | piece | file |
//! | --- | --- |
//! | meshes as surfaces: points (face + barycentrics), snapping a click, adjacency | [`surface`] |
//! | geodesic polar coordinates (log map by face unfolding), straightest geodesics (exp map) | [`geodesic`] |
//! | the three hand regions (fingers, thumb, palm); `contact_vertices_bodyparts.json`, `contact_vertices_sparse.json` | [`regions`] |
//! | vertex painting: a geodesic brush, draw / erase, per region | [`paint`] |
//! | the contact axis of a patch and its two-click transfer onto the object → PICO `corresponding_contacts.json` | [`transfer`] |
//! | the 41 flat hand poses and the closest one to a hand pose (the hand a transfer uses) | [`flat_pool`] |
//!
//! Verification, scale and clips:
//!
//! | piece | file | paper |
//! | --- | --- | --- |
//! | inter-annotator agreement: Fleiss' κ, DECO's per-vertex contact κ | [`agreement`] | κ_h, κ_o (§3.1, §3.2; supp. "Annotations Verification") |
//! | degrees-of-scale VLM prompts and the reading of their answers | [`scale_prompt`] (its prose reader: `scale_text.rs`) | "Scaling the Objects"; supp. "VLM Scale Estimates", "Object Scale Prompts" |
//! | clip-level propagation of the centre frame's object-to-hand pose, with per-frame confidence | [`propagate`] | "Clip-level annotations" (§3.3) |
//!
//! The web tool that drives painting and transfer, saves the three files and runs EC-fit is
//! `examples/annotate` (its README has the sample folder and the API).

pub mod agreement;
pub mod flat_pool;
pub mod geodesic;
pub mod paint;
pub mod propagate;
pub mod regions;
pub mod scale_prompt;
mod scale_text;
pub mod surface;
pub mod transfer;
