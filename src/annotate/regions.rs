//! The three contact regions of the dense hand — the four fingers, the thumb, the palm — and
//! EPIC-Contact's per-region contact files.
//!
//! **Regions.** EPIC-Contact divides the 3106-vertex hand into fingers, thumb and palm (§3.2)
//! by a part segmentation it does not publish. hopgpu derives one from MANO's skinning
//! weights ([`HandRegions::from_weights`]): a MANO vertex's weight on each region is the sum of
//! its weights on the region's joints — palm: the wrist (joint 0); thumb: joints 13–15;
//! fingers: joints 1–12 (index, middle, pinky, ring) — and the vertex belongs to the region
//! of largest weight (ties to the earlier of fingers, thumb, palm). An edge midpoint of the
//! dense hand is skinned with the mean of its two ends' weights, so its region weights are
//! the means of theirs. The thenar eminence, skinned to the thumb's first joint, is thumb
//! here; a user with EPIC's own segmentation passes it through [`HandRegions::from_labels`]
//! or as a complete bodyparts file ([`HandRegions::from_bodyparts`]).
//!
//! **Files** (as EPIC-Contact's clip folders hold them, read from public tools that consume
//! the dataset; no dataset file is reproduced here):
//!
//! ```json
//! contact_vertices_bodyparts.json   {"fingers": [dense ids], "thumb": [...], "palm": [...]}
//! contact_vertices_sparse.json      {"fingers": [MANO ids],  "thumb": [...], "palm": [...]}
//! ```
//!
//! The bodyparts file lists the painted vertices of the 3106-vertex dense hand per region;
//! the sparse file is its image on MANO's 778 vertices: per region, the sorted distinct
//! MANO vertices that the dense→sparse map ([`crate::hand::dense::DenseHand::dense_to_sparse`]
//! or published EC-fit's `sparse_dense_mapping.json`) sends the region's dense vertices to.
//! A region absent from a file is empty; ids are written sorted ascending, each once.

use std::path::Path;

use crate::error::{Error, Result};
use crate::hand::dense::{DenseHand, NUM_DENSE_VERTS};
use crate::hand::model::{NUM_JOINTS, NUM_VERTS};

/// A contact region of the hand.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Region {
    /// Index, middle, ring and pinky fingers.
    Fingers,
    /// The thumb.
    Thumb,
    /// The palm.
    Palm,
}

/// The regions in file order.
pub const REGIONS: [Region; 3] = [Region::Fingers, Region::Thumb, Region::Palm];

impl Region {
    /// The region's key in EPIC-Contact's files (`fingers`, `thumb`, `palm`); also the suffix
    /// of its PICO region names (`humanShapefingers`, `objShapefingers`).
    pub fn name(self) -> &'static str {
        match self {
            Region::Fingers => "fingers",
            Region::Thumb => "thumb",
            Region::Palm => "palm",
        }
    }

    /// The region of a file key.
    pub fn from_name(name: &str) -> Option<Region> {
        REGIONS.into_iter().find(|r| r.name() == name)
    }

    fn index(self) -> usize {
        self as usize
    }

    /// The region of MANO joint `j` (wrist → palm, 13–15 → thumb, else fingers).
    pub fn of_joint(j: usize) -> Region {
        match j {
            0 => Region::Palm,
            13..=15 => Region::Thumb,
            _ => Region::Fingers,
        }
    }
}

/// Per-region vertex lists (dense or MANO ids), the content of a bodyparts or sparse file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BodyParts {
    /// Sorted, distinct ids per region, in [`REGIONS`] order.
    pub lists: [Vec<u32>; 3],
}

impl BodyParts {
    /// The ids of `region`.
    pub fn get(&self, region: Region) -> &[u32] {
        &self.lists[region.index()]
    }

    /// Every id of every region, sorted.
    pub fn all(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self.lists.concat();
        v.sort_unstable();
        v
    }

    /// The MANO image of dense lists through `dense_to_sparse` (\[3106\] MANO ids): per region,
    /// the sorted distinct MANO vertices its dense vertices map to. Several dense vertices
    /// share a MANO vertex, so at a region border one MANO vertex can be under two regions
    /// (which [`BodyParts::parse`] accepts in a sparse file).
    pub fn to_sparse(&self, dense_to_sparse: &[u32]) -> Result<BodyParts> {
        if dense_to_sparse.len() != NUM_DENSE_VERTS {
            return Err(Error::shape(
                "dense → sparse map",
                format!("[{NUM_DENSE_VERTS}]"),
                format!("[{}]", dense_to_sparse.len()),
            ));
        }
        let mut out = BodyParts::default();
        for (k, list) in self.lists.iter().enumerate() {
            let mut s = Vec::with_capacity(list.len());
            for &d in list {
                let m = *dense_to_sparse.get(d as usize).ok_or_else(|| {
                    Error::Invalid(format!(
                        "`{}`: dense vertex {d} is past the {NUM_DENSE_VERTS}",
                        REGIONS[k].name()
                    ))
                })?;
                if m as usize >= NUM_VERTS {
                    return Err(Error::Invalid(format!(
                        "dense → sparse map: entry {d} = {m} is past the {NUM_VERTS} MANO vertices"
                    )));
                }
                s.push(m);
            }
            s.sort_unstable();
            s.dedup();
            out.lists[k] = s;
        }
        Ok(out)
    }

    /// The JSON text of the file (keys in [`REGIONS`] order, every region present).
    pub fn to_json(&self) -> String {
        let body: Vec<String> = REGIONS
            .iter()
            .map(|r| {
                let ids: Vec<String> = self.get(*r).iter().map(u32::to_string).collect();
                format!("\"{}\": [{}]", r.name(), ids.join(", "))
            })
            .collect();
        format!("{{{}}}\n", body.join(", "))
    }

    /// Writes [`BodyParts::to_json`] to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_json()).map_err(|e| Error::io(path, e))
    }

    /// Parses a bodyparts (`vertices` = 3106) or sparse (`vertices` = 778) file's text;
    /// `source` names it in errors. Refused, naming the key and position: anything but an
    /// object of the three region keys, a list of other than non-negative integers, an id at
    /// or past `vertices`, and — in a bodyparts file — an id listed under two regions (a
    /// dense vertex is in one region; a sparse file's MANO vertex can be the image of dense
    /// vertices of two, see [`BodyParts::to_sparse`]). Duplicates within a region are merged.
    pub fn parse(source: &str, text: &str, vertices: usize) -> Result<BodyParts> {
        let bad = |m: String| Error::format(source, format!("contact vertices: {m}"));
        let json: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let obj = json.as_object().ok_or_else(|| {
            bad("expected an object of region lists (`fingers`, `thumb`, `palm`)".into())
        })?;
        let mut out = BodyParts::default();
        let mut owner: Vec<Option<Region>> = vec![None; vertices];
        for (key, value) in obj {
            let region = Region::from_name(key).ok_or_else(|| {
                bad(format!(
                    "unknown region `{key}` (the regions are `fingers`, `thumb`, `palm`)"
                ))
            })?;
            let list = value
                .as_array()
                .ok_or_else(|| bad(format!("`{key}` is not a list of vertex ids")))?;
            let mut ids = Vec::with_capacity(list.len());
            for (i, v) in list.iter().enumerate() {
                let id = v
                    .as_u64()
                    .ok_or_else(|| bad(format!("`{key}[{i}]` = {v} is not a vertex id")))?;
                if id as usize >= vertices {
                    return Err(bad(format!(
                        "`{key}[{i}]` = {id} is past the {vertices} vertices"
                    )));
                }
                match owner[id as usize] {
                    Some(o) if o != region && vertices == NUM_DENSE_VERTS => {
                        return Err(bad(format!(
                            "`{key}[{i}]` = {id} is also listed under `{}`",
                            o.name()
                        )))
                    }
                    _ => owner[id as usize] = Some(region),
                }
                ids.push(id as u32);
            }
            ids.sort_unstable();
            ids.dedup();
            out.lists[region.index()] = ids;
        }
        Ok(out)
    }

    /// Reads a bodyparts (`vertices` = 3106) or sparse (`vertices` = 778) file.
    pub fn load(path: &Path, vertices: usize) -> Result<BodyParts> {
        let text = crate::io::read_text(path, crate::io::MAX_JSON_FILE_BYTES)?;
        BodyParts::parse(&path.display().to_string(), &text, vertices)
    }
}

/// The region of every dense-hand vertex.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HandRegions {
    /// \[3106\] regions, dense numbering.
    pub of_vertex: Vec<Region>,
}

impl HandRegions {
    /// Regions from MANO skinning weights ([778 × 16], rows the vertices) and the dense hand's
    /// edges (the rule in the module documentation).
    pub fn from_weights(weights: &[f32], dense: &DenseHand) -> Result<HandRegions> {
        if weights.len() != NUM_VERTS * NUM_JOINTS {
            return Err(Error::shape(
                "skinning weights",
                format!("[{NUM_VERTS}, {NUM_JOINTS}]"),
                format!("{} values", weights.len()),
            ));
        }
        if dense.edges.len() + NUM_VERTS != NUM_DENSE_VERTS {
            return Err(Error::shape(
                "dense hand edges",
                format!("[{}]", NUM_DENSE_VERTS - NUM_VERTS),
                format!("[{}]", dense.edges.len()),
            ));
        }
        let mut sums = vec![[0.0f64; 3]; NUM_VERTS];
        for (v, row) in weights.chunks_exact(NUM_JOINTS).enumerate() {
            for (j, w) in row.iter().enumerate() {
                if !w.is_finite() {
                    return Err(Error::Invalid(format!(
                        "skinning weight [{v}, {j}] = {w} is not finite"
                    )));
                }
                sums[v][Region::of_joint(j).index()] += *w as f64;
            }
        }
        let pick = |s: [f64; 3]| {
            let mut best = 0;
            for k in 1..3 {
                if s[k] > s[best] {
                    best = k;
                }
            }
            REGIONS[best]
        };
        let mut of_vertex: Vec<Region> = sums.iter().map(|s| pick(*s)).collect();
        for &[a, b] in &dense.edges {
            let (sa, sb) = (sums[a as usize], sums[b as usize]);
            of_vertex.push(pick(std::array::from_fn(|k| 0.5 * (sa[k] + sb[k]))));
        }
        Ok(HandRegions { of_vertex })
    }

    /// Regions given per dense vertex ([3106]).
    pub fn from_labels(of_vertex: Vec<Region>) -> Result<HandRegions> {
        if of_vertex.len() != NUM_DENSE_VERTS {
            return Err(Error::shape(
                "hand regions",
                format!("[{NUM_DENSE_VERTS}]"),
                format!("[{}]", of_vertex.len()),
            ));
        }
        Ok(HandRegions { of_vertex })
    }

    /// Regions from a complete segmentation in bodyparts form: every dense vertex listed under
    /// exactly one region (a vertex under two is refused by [`BodyParts::parse`]).
    pub fn from_bodyparts(parts: &BodyParts) -> Result<HandRegions> {
        let mut of_vertex: Vec<Option<Region>> = vec![None; NUM_DENSE_VERTS];
        for r in REGIONS {
            for &v in parts.get(r) {
                let slot = of_vertex.get_mut(v as usize).ok_or_else(|| {
                    Error::Invalid(format!(
                        "segmentation: `{}` vertex {v} is past the {NUM_DENSE_VERTS}",
                        r.name()
                    ))
                })?;
                *slot = Some(r);
            }
        }
        let missing: Vec<usize> = (0..NUM_DENSE_VERTS)
            .filter(|&v| of_vertex[v].is_none())
            .collect();
        if !missing.is_empty() {
            return Err(Error::Invalid(format!(
                "segmentation: {} of the {NUM_DENSE_VERTS} dense vertices are in no region \
                 (first: {:?})",
                missing.len(),
                &missing[..missing.len().min(5)]
            )));
        }
        Ok(HandRegions {
            of_vertex: of_vertex.into_iter().flatten().collect(),
        })
    }

    /// The vertices of `region`, ascending.
    pub fn vertices(&self, region: Region) -> Vec<u32> {
        (0..self.of_vertex.len() as u32)
            .filter(|&v| self.of_vertex[v as usize] == region)
            .collect()
    }

    /// Splits `vertices` (dense ids) by region, sorted and distinct; an id past the regions is
    /// an error.
    pub fn split(&self, vertices: &[u32]) -> Result<BodyParts> {
        let mut out = BodyParts::default();
        for &v in vertices {
            let r = self.of_vertex.get(v as usize).ok_or_else(|| {
                Error::Invalid(format!(
                    "vertex {v} is past the {} dense-hand vertices",
                    self.of_vertex.len()
                ))
            })?;
            out.lists[r.index()].push(v);
        }
        for l in &mut out.lists {
            l.sort_unstable();
            l.dedup();
        }
        Ok(out)
    }
}
