//! An object template: a closed triangle mesh in the canonical object frame, with per-vertex
//! regions (body / handle / lid) and articulation parts, and the metadata the rest of the
//! system needs (diameter, symmetry axis, keypoints, root).
//!
//! # Canonical frame
//!
//! Metres. **+y is up**; the origin is the centre of the object's base (its lowest point on the
//! symmetry axis), so the base rests on y = 0. A handle, when the category has one, points along
//! **+x**. A rotationally symmetric body has its axis on the y axis. An articulated template
//! hinges its top part about an axis parallel to z through [`Articulation::pivot`]; the angle
//! rotates about z = [0, 0, −1], as ARCTIC does.

/// The nine EPIC-Contact categories, the articulated stand-in, and user meshes.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Category {
    /// Mug (with a handle).
    Mug,
    /// Pan (with a handle).
    Pan,
    /// Drinking glass.
    Glass,
    /// Cup without a handle.
    Cup,
    /// Saucepan (with a handle).
    Saucepan,
    /// Bottle.
    Bottle,
    /// Plate.
    Plate,
    /// Bowl.
    Bowl,
    /// Can.
    Can,
    /// A box with a hinged lid (ARCTIC-style two-part articulated object).
    Box,
    /// A user mesh with the given name.
    Custom(String),
}

impl Category {
    /// The nine EPIC-Contact categories, in a fixed order (class index = position).
    pub const EPIC: [Category; 9] = [
        Category::Mug,
        Category::Pan,
        Category::Glass,
        Category::Cup,
        Category::Saucepan,
        Category::Bottle,
        Category::Plate,
        Category::Bowl,
        Category::Can,
    ];

    /// Lower-case name (`mug`, `pan`, …, `box`, or the custom name).
    pub fn name(&self) -> &str {
        match self {
            Category::Mug => "mug",
            Category::Pan => "pan",
            Category::Glass => "glass",
            Category::Cup => "cup",
            Category::Saucepan => "saucepan",
            Category::Bottle => "bottle",
            Category::Plate => "plate",
            Category::Bowl => "bowl",
            Category::Can => "can",
            Category::Box => "box",
            Category::Custom(n) => n,
        }
    }

    /// Parses a category name (case-insensitive); unknown names are custom.
    pub fn from_name(name: &str) -> Category {
        let lc = name.to_lowercase();
        Category::EPIC
            .iter()
            .chain(std::iter::once(&Category::Box))
            .find(|c| c.name() == lc)
            .cloned()
            .unwrap_or(Category::Custom(name.to_string()))
    }
}

/// What a vertex belongs to, for non-uniform scaling.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Region {
    /// The main body.
    Body,
    /// A handle, scaled apart from the body (OBJ objects whose name contains `handle`).
    Handle,
    /// The hinged lid of the articulated box.
    Lid,
}

/// ARCTIC's part ids: 1 = top (moves with the articulation), 2 = bottom.
pub const PART_TOP: u8 = 1;
/// See [`PART_TOP`]. One-part objects are all bottom, so their root is their centroid.
pub const PART_BOTTOM: u8 = 2;

/// The hinge of an articulated template.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Articulation {
    /// A point on the hinge axis (metres, canonical frame); the axis is parallel to z.
    pub pivot: [f32; 3],
    /// The hinge axis (unit); ARCTIC's convention is [0, 0, −1].
    pub axis: [f32; 3],
}

/// A closed, outward-oriented triangle mesh in the canonical frame.
#[derive(Clone, Debug)]
pub struct Mesh {
    /// Vertices, metres.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Region of each vertex.
    pub regions: Vec<Region>,
    /// ARCTIC part id of each vertex ([`PART_TOP`] or [`PART_BOTTOM`]).
    pub parts: Vec<u8>,
}

impl Mesh {
    /// The vertices as one flat [V × 3] array (metres), the layout the kernels take.
    pub fn flat_vertices(&self) -> Vec<f32> {
        self.vertices.iter().flatten().copied().collect()
    }
}
