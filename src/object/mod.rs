//! Objects: the procedural template pool of the nine EPIC-Contact categories (and an
//! articulated box), user OBJ templates, degrees-of-scale scaling, metadata (diameter,
//! symmetry, keypoints, root) and batched posing on the GPU.

pub mod load;
pub mod pool;
pub mod pose;
pub mod procedural;
pub mod scale;
pub mod template;

pub use pool::{Template, TemplatePool};
pub use scale::DegreesOfScale;
pub use template::{Articulation, Category, Mesh, Region};
