//! Procedural template meshes for the nine EPIC-Contact categories and the articulated box.
//!
//! Every template is built from a few small, std-only helpers:
//!
//! * `Profile` + `revolve`: a profile curve (radius vs height, metres) revolved about +y.
//!   Profiles start and end on the axis, so the result is closed; vessels trace outer wall →
//!   rim → inner wall → inner floor, giving a closed solid shell whose cavity is open at the top.
//! * `tube`: rings of vertices along a polyline with an elliptical cross-section, capped at
//!   both ends — used for handles, which are separate closed components (not welded to the
//!   body; they touch or slightly intersect it).
//! * `rounded_box`: a cuboid with rounded edges, from a surface lattice.
//! * `merge`: concatenates meshes (components stay separate).
//!
//! All meshes are in the canonical frame of [`super::template`]: metres, +y up, origin at the
//! centre of the base (base on y = 0), handle along +x, symmetry axis = y axis.
//! [`closed_surface_report`] checks that a mesh is watertight and outward-oriented.

use super::template::*;
use std::collections::HashMap;
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

/// The procedural template of a category (not `Custom`): (mesh, hinge for `Box` only).
///
/// Deterministic: the same category always gives bit-identical meshes.
pub fn template_mesh(category: &Category) -> Option<(Mesh, Option<Articulation>)> {
    let mesh = match category {
        Category::Mug => mug(),
        Category::Pan => pan(),
        Category::Glass => glass(),
        Category::Cup => cup(),
        Category::Saucepan => saucepan(),
        Category::Bottle => bottle(),
        Category::Plate => plate(),
        Category::Bowl => bowl(),
        Category::Can => can(),
        Category::Box => {
            let (mesh, hinge) = hinged_box();
            return Some((mesh, Some(hinge)));
        }
        Category::Custom(_) => return None,
    };
    Some((mesh, None))
}

/// Human-readable problems that keep `mesh` from being a closed, consistently outward-oriented
/// surface: bad indices, degenerate faces, open edges (used by one face), non-manifold edges
/// (more than two faces), inconsistently oriented edges (two faces traversing the edge the same
/// way) and a non-positive signed volume. Empty when the mesh is watertight and outward.
pub fn closed_surface_report(mesh: &Mesh) -> Vec<String> {
    let n = mesh.vertices.len();
    let mut problems = Vec::new();
    let bad_index = mesh
        .faces
        .iter()
        .filter(|f| f.iter().any(|&i| i as usize >= n))
        .count();
    if bad_index > 0 {
        problems.push(format!(
            "{bad_index} faces refer past the {n} vertices (not checked further)"
        ));
        return problems;
    }
    if mesh.faces.is_empty() {
        problems.push("the mesh has no faces".to_string());
        return problems;
    }
    // Degenerate faces: a repeated index or (numerically) zero area.
    let degenerate = mesh
        .faces
        .iter()
        .filter(|f| f[0] == f[1] || f[1] == f[2] || f[0] == f[2] || face_area(mesh, f) <= 1e-14)
        .count();
    if degenerate > 0 {
        problems.push(format!("{degenerate} degenerate (zero-area) faces"));
    }
    // Per undirected edge: how often it is used as (lo → hi) and as (hi → lo).
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::new();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if a == b {
                continue;
            }
            let e = edges.entry((a.min(b), a.max(b))).or_insert((0, 0));
            if a < b {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    let (mut open, mut non_manifold, mut inconsistent) = (0usize, 0usize, 0usize);
    for &(fw, bw) in edges.values() {
        match fw + bw {
            1 => open += 1,
            2 if fw != 1 => inconsistent += 1,
            2 => {}
            _ => non_manifold += 1,
        }
    }
    if open > 0 {
        problems.push(format!(
            "{open} open (boundary) edges: the surface is not closed"
        ));
    }
    if non_manifold > 0 {
        problems.push(format!(
            "{non_manifold} non-manifold edges (shared by more than two faces)"
        ));
    }
    if inconsistent > 0 {
        problems.push(format!(
            "{inconsistent} inconsistently oriented edges (neighbouring faces wound oppositely)"
        ));
    }
    let volume = signed_volume(mesh);
    if volume <= 0.0 {
        problems.push(format!(
            "signed volume {volume:.3e} m³ is not positive: faces are wound inward (expected counter-clockwise seen from outside)"
        ));
    }
    problems
}

/// Σ over faces of v0·(v1×v2)/6 (m³, f64): positive for a closed outward-oriented surface.
fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices[i as usize].map(f64::from));
            let cross = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            (a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2]) / 6.0
        })
        .sum()
}

/// Area of a face, m² (f64).
fn face_area(mesh: &Mesh, f: &[u32; 3]) -> f64 {
    let [a, b, c] = f.map(|i| mesh.vertices[i as usize].map(f64::from));
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let x = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
}

// ---------------------------------------------------------------------------------------------
// Templates. Sizes are typical real objects (metres).
// ---------------------------------------------------------------------------------------------

/// Mug: body ⌀0.085 × 0.095 with 4 mm walls and a 7 mm floor; a D-shaped handle loop on +x
/// (overall ≈ 0.12 wide in x).
fn mug() -> Mesh {
    let (r, h) = (0.0425, 0.095);
    let body = vessel(&VesselSpec {
        bottom_radius: r,
        top_radius: r,
        height: h,
        wall: 0.004,
        floor: 0.007,
        foot_fillet: 0.004,
        segments: 40,
        max_step: 0.01,
    });
    // The handle's centre line: half an ellipse in the xz = 0 plane, starting and ending
    // horizontally 2 mm inside the outer wall so the caps sit within the 4 mm wall.
    let (cx, cy, ax, ay) = (r - 0.002, 0.05, 0.031, 0.027);
    let path: Vec<[f32; 3]> = (0..=24)
        .map(|i| {
            let phi = FRAC_PI_2 - PI * i as f32 / 24.0;
            [cx + ax * phi.cos(), cy + ay * phi.sin(), 0.0]
        })
        .collect();
    // Flat-ish handle: 12 mm wide (z), 8 mm thick in the loop plane.
    let handle = tube(
        &path,
        &|_| (0.006, 0.004),
        [0.0, 0.0, 1.0],
        12,
        Region::Handle,
    );
    merge(&[body, handle])
}

/// Frying pan: ⌀0.28 at the rim, ⌀0.22 base, 0.055 high, 4 mm walls;
/// a 0.32 m flat handle along +x rising slightly (overall ≈ 0.59 × 0.07 × 0.28).
fn pan() -> Mesh {
    let (rb, rt, h) = (0.11, 0.14, 0.055);
    let body = vessel(&VesselSpec {
        bottom_radius: rb,
        top_radius: rt,
        height: h,
        wall: 0.004,
        floor: 0.005,
        foot_fillet: 0.015,
        segments: 48,
        max_step: 0.02,
    });
    // Start on the flared outer wall at y = 0.042, then run 0.32 m out, rising to y ≈ 0.062.
    let y0 = 0.042;
    let x0 = rb + (rt - rb) * y0 / h - 0.001;
    let path = bent_bar(x0, y0, 0.32, 0.020, 16);
    // 28 mm wide, 16 mm thick, widening slightly towards the grip end.
    let handle = tube(
        &path,
        &|t| (0.014 + 0.003 * t, 0.008),
        [0.0, 0.0, 1.0],
        12,
        Region::Handle,
    );
    merge(&[body, handle])
}

/// Drinking glass: tapered, ⌀0.06 base, ⌀0.075 rim, 0.13 high, 2.5 mm walls, 10 mm base.
fn glass() -> Mesh {
    vessel(&VesselSpec {
        bottom_radius: 0.03,
        top_radius: 0.0375,
        height: 0.13,
        wall: 0.0025,
        floor: 0.010,
        foot_fillet: 0.003,
        segments: 40,
        max_step: 0.013,
    })
}

/// Paper / coffee cup without handle: tapered, ⌀0.055 base, ⌀0.08 rim, 0.10 high, 2 mm walls.
fn cup() -> Mesh {
    vessel(&VesselSpec {
        bottom_radius: 0.0275,
        top_radius: 0.04,
        height: 0.10,
        wall: 0.002,
        floor: 0.003,
        foot_fillet: 0.002,
        segments: 40,
        max_step: 0.011,
    })
}

/// Saucepan: straight-walled body ⌀0.18 × 0.10, 4 mm walls; a 0.18 m round handle along +x
/// from just below the rim, rising slightly (overall ≈ 0.36 in x).
fn saucepan() -> Mesh {
    let (r, h) = (0.09, 0.10);
    let body = vessel(&VesselSpec {
        bottom_radius: r,
        top_radius: r,
        height: h,
        wall: 0.004,
        floor: 0.005,
        foot_fillet: 0.008,
        segments: 48,
        max_step: 0.016,
    });
    let path = bent_bar(r - 0.002, 0.085, 0.178, 0.008, 14);
    let handle = tube(
        &path,
        &|t| (0.011 + 0.002 * t, 0.008),
        [0.0, 0.0, 1.0],
        12,
        Region::Handle,
    );
    merge(&[body, handle])
}

/// Bottle: a closed solid, ⌀0.07 body up to 0.13, a rounded shoulder into a ⌀0.026 neck, and a
/// ⌀0.031 cap on top (0.21 high overall).
fn bottle() -> Mesh {
    let (r, neck, cap) = (0.035, 0.013, 0.0155);
    let mut p = Profile::new(0.011);
    p.to(r - 0.005, 0.0);
    p.arc([r - 0.005, 0.005], 0.005, -FRAC_PI_2, 0.0, 4);
    p.to(r, 0.13);
    // Shoulder: a smooth (cosine) blend from the body radius down to the neck radius.
    for i in 1..=10 {
        let t = i as f32 / 10.0;
        let s = 0.5 - 0.5 * (PI * t).cos();
        p.push(r + (neck - r) * s, 0.13 + 0.045 * t);
    }
    p.to(neck, 0.188);
    p.push(cap, 0.188); // the cap's lower edge
    p.to(cap, 0.208);
    p.arc([cap - 0.002, 0.208], 0.002, 0.0, FRAC_PI_2, 3);
    p.to(0.0, 0.21);
    revolve(&p.points, 40, Region::Body)
}

/// Plate: ⌀0.20 × 0.015, a shallow solid of revolution 3.5 mm thick: a flat well out to
/// r = 0.06, then a sloping raised rim with a rounded edge.
fn plate() -> Mesh {
    let (r, h, t): (f32, f32, f32) = (0.10, 0.015, 0.0035);
    // The rim's rounded edge (centre, radius t/2) and the slope of the rim's mid-surface.
    let c = [r - t / 2.0, h - t / 2.0];
    let alpha = ((c[1] - t / 2.0) / (c[0] - 0.06)).atan();
    let (s, co) = alpha.sin_cos();
    let mut p = Profile::new(0.01);
    p.to(0.06, 0.0);
    p.to(c[0] + t / 2.0 * s, c[1] - t / 2.0 * co); // underside of the rim
    p.arc(c, t / 2.0, alpha - FRAC_PI_2, alpha + FRAC_PI_2, 6);
    p.to(0.06 - t / 2.0 * s, t); // top of the rim, back into the well
    p.to(0.0, t);
    revolve(&p.points, 48, Region::Body)
}

/// Bowl: ⌀0.16 × 0.07, elliptical walls (4 mm at the rim) on a ⌀0.072 foot ring.
fn bowl() -> Mesh {
    let (r, h, wall) = (0.08, 0.07, 0.004);
    let top = h - wall / 2.0; // the rim's half-round is centred here
    let mut p = Profile::new(0.007);
    p.to(0.033, 0.0);
    p.arc([0.033, 0.003], 0.003, -FRAC_PI_2, 0.0, 3);
    // Outer wall: a quarter ellipse centred on the axis at the rim height, from where it meets
    // the foot ring (lifted 3 mm at the foot, blending to 0 at the rim) up to the rim.
    let phi0 = (0.036f32 / r).asin();
    for i in 0..=14 {
        let u = i as f32 / 14.0;
        let phi = phi0 + (FRAC_PI_2 - phi0) * u;
        p.push(r * phi.sin(), top - top * phi.cos() + 0.003 * (1.0 - u));
    }
    // Rounded rim, then the inner ellipse down to the floor (9 mm thick) at the axis.
    p.arc([r - wall / 2.0, top], wall / 2.0, 0.0, PI, 5);
    let (ri, hi) = (r - wall, top - 0.009);
    for i in 1..=16 {
        let phi = FRAC_PI_2 * (1.0 - i as f32 / 16.0);
        p.push(ri * phi.sin(), top - hi * phi.cos());
    }
    revolve(&p.points, 40, Region::Body)
}

/// Drink can: a closed solid, ⌀0.066 × 0.122, with the bottom chamfer, neck, rim and recessed
/// top of a standard 330 ml can.
fn can() -> Mesh {
    let (r, h) = (0.033, 0.122);
    let mut p = Profile::new(0.008);
    p.to(0.025, 0.0);
    p.to(r - 0.002, 0.007);
    p.arc([r - 0.002, 0.009], 0.002, -FRAC_PI_2, 0.0, 3);
    p.to(r, 0.108);
    p.to(0.029, 0.117); // the neck
    p.to(0.029, h - 0.0005);
    p.arc([0.0285, h - 0.0005], 0.0005, 0.0, PI, 4); // the rim's top, 1 mm wide
    p.to(0.0265, h - 0.004); // the lid, recessed 4 mm
    p.to(0.0, h - 0.004);
    revolve(&p.points, 40, Region::Body)
}

/// The articulated box: a closed rounded cuboid 0.158 × 0.09 × 0.098 (bottom part) with a
/// 0.16 × 0.01 × 0.10 lid slab (top part, region `Lid`) resting on it.
///
/// The hinge is the lid's lower edge at **x = +0.08** (y = 0.09, z = 0), axis [0, 0, −1]:
/// rotating by a positive angle about −z, i.e. R_z(−θ), turns the lid's far edge (x = −0.08)
/// upward, which opens the lid. (A hinge at x = −0.08 would swing the lid into the box.)
fn hinged_box() -> (Mesh, Articulation) {
    let (hx, hz, base_h, lid_t) = (0.08, 0.05, 0.09, 0.01);
    let bottom = rounded_box(
        [0.0, base_h / 2.0, 0.0],
        [hx - 0.001, base_h / 2.0, hz - 0.001],
        0.006,
        [8, 5, 5],
        2,
        Region::Body,
        PART_BOTTOM,
    );
    let lid = rounded_box(
        [0.0, base_h + lid_t / 2.0, 0.0],
        [hx, lid_t / 2.0, hz],
        0.003,
        [8, 1, 5],
        2,
        Region::Lid,
        PART_TOP,
    );
    let hinge = Articulation {
        pivot: [hx, base_h, 0.0],
        axis: [0.0, 0.0, -1.0],
    };
    (merge(&[bottom, lid]), hinge)
}

// ---------------------------------------------------------------------------------------------
// Helpers.
// ---------------------------------------------------------------------------------------------

/// A vessel: a tapered solid shell of revolution, open at the top.
struct VesselSpec {
    /// Outer radius at the base, m.
    bottom_radius: f32,
    /// Outer radius at the rim, m.
    top_radius: f32,
    /// Overall height (base to rim top), m.
    height: f32,
    /// Wall thickness (measured horizontally), m; the rim is a half-round of this diameter.
    wall: f32,
    /// Floor thickness, m: the inner floor is at y = `floor`.
    floor: f32,
    /// Radius of the rounded outer base edge, m.
    foot_fillet: f32,
    /// Angular segments of the revolution.
    segments: usize,
    /// Longest profile segment on straight runs, m.
    max_step: f32,
}

/// Revolves a vessel profile: base → outer wall → half-round rim → inner wall → inner floor.
fn vessel(s: &VesselSpec) -> Mesh {
    let (rb, rt, h, w, f) = (s.bottom_radius, s.top_radius, s.height, s.wall, s.floor);
    // Outer and inner radius at height y (a straight taper), and the wall's lean from
    // vertical; `w` is horizontal, so the wall is w·cos(lean) thick perpendicular to itself.
    let outer = |y: f32| rb + (rt - rb) * y / h;
    let inner = |y: f32| outer(y) - w;
    let lean = ((rt - rb) / h).atan();
    let (sl, cl) = lean.sin_cos();
    let mut p = Profile::new(s.max_step);
    // Outer base edge: a fillet tangent to the base (y = 0) and to the leaning wall.
    let fo = s.foot_fillet;
    let c = [outer(fo) - fo / cl, fo];
    p.to(c[0], 0.0);
    p.arc(c, fo, -FRAC_PI_2, -lean, 4);
    // Half-round rim centred mid-wall, tangent to both walls.
    let rr = 0.5 * w * cl;
    let rim = [outer(h - rr) - w / 2.0, h - rr];
    p.to(rim[0] + rr * cl, rim[1] - rr * sl);
    p.arc(rim, rr, -lean, PI - lean, 6);
    // Inner wall down to the inner floor fillet (concave), then the floor to the axis.
    let fi = (0.6 * fo).max(0.5 * w);
    let ci = [inner(f + fi) - fi / cl, f + fi];
    p.to(ci[0] + fi * cl, ci[1] - fi * sl);
    p.arc(ci, fi, -lean, -FRAC_PI_2, 3);
    p.to(0.0, f);
    revolve(&p.points, s.segments, Region::Body)
}

/// A horizontal bar centre line along +x: starts at (x0, y0, 0), runs `length` out and rises by
/// `rise` along a smooth (quadratic) curve — a pan handle.
fn bent_bar(x0: f32, y0: f32, length: f32, rise: f32, n: usize) -> Vec<[f32; 3]> {
    (0..=n)
        .map(|i| {
            let t = i as f32 / n as f32;
            [x0 + length * t, y0 + rise * t * t, 0.0]
        })
        .collect()
}

/// A profile curve in the (radius, height) half-plane, m, traced with the solid on the left
/// (for a solid: outward along the base, up the outside, back in along the top).
struct Profile {
    points: Vec<[f32; 2]>,
    /// Longest segment [`Profile::to`] emits, m.
    max_step: f32,
}

impl Profile {
    /// A profile starting at the base centre (0, 0).
    fn new(max_step: f32) -> Profile {
        Profile {
            points: vec![[0.0, 0.0]],
            max_step,
        }
    }

    /// Appends one point (skipped if it repeats the last one).
    fn push(&mut self, r: f32, y: f32) {
        let last = *self.points.last().unwrap();
        if (last[0] - r).abs() + (last[1] - y).abs() > 1e-6 {
            self.points.push([r.max(0.0), y]);
        }
    }

    /// A straight line to (r, y), subdivided into steps of at most `max_step`.
    fn to(&mut self, r: f32, y: f32) {
        let last = *self.points.last().unwrap();
        let len = ((r - last[0]).powi(2) + (y - last[1]).powi(2)).sqrt();
        let n = (len / self.max_step).ceil().max(1.0) as usize;
        for i in 1..=n {
            let t = i as f32 / n as f32;
            self.push(last[0] + (r - last[0]) * t, last[1] + (y - last[1]) * t);
        }
    }

    /// A circular arc (centre, radius) from angle `a0` to `a1` (radians, from +r toward +y),
    /// in `n` steps; its start should coincide with the current point.
    fn arc(&mut self, centre: [f32; 2], radius: f32, a0: f32, a1: f32, n: usize) {
        for i in 0..=n {
            let a = a0 + (a1 - a0) * i as f32 / n as f32;
            self.push(centre[0] + radius * a.cos(), centre[1] + radius * a.sin());
        }
    }
}

/// Revolves a profile (radius, height) about +y with `segments` angular steps.
///
/// The profile must start and end on the axis (r = 0) and be traced with the solid on its left
/// (see [`Profile`]); points on the axis become single pole vertices, so the surface is closed
/// and outward. Vertex angle θ maps to (r cos θ, y, r sin θ), so θ = 0 is +x.
fn revolve(profile: &[[f32; 2]], segments: usize, region: Region) -> Mesh {
    let n = profile.len();
    assert!(
        n >= 3 && profile[0][0] == 0.0 && profile[n - 1][0] == 0.0,
        "a revolved profile must start and end on the axis"
    );
    assert!(
        profile[1..n - 1].iter().all(|p| p[0] > 1e-7),
        "only a profile's end points may lie on the axis"
    );
    let mut m = Mesh::empty();
    // Ring index → first vertex id (one vertex for a point on the axis).
    let mut rings: Vec<(u32, bool)> = Vec::with_capacity(profile.len());
    for &[r, y] in profile {
        let first = m.vertices.len() as u32;
        let pole = r <= 1e-7;
        if pole {
            m.push([0.0, y, 0.0], region, PART_BOTTOM);
        } else {
            for j in 0..segments {
                let th = TAU * j as f32 / segments as f32;
                m.push([r * th.cos(), y, r * th.sin()], region, PART_BOTTOM);
            }
        }
        rings.push((first, pole));
    }
    let at = |(first, pole): (u32, bool), j: usize| {
        if pole {
            first
        } else {
            first + (j % segments) as u32
        }
    };
    for w in rings.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        for j in 0..segments {
            // Quad (profile i, θj) (i+1, θj) (i+1, θj+1) (i, θj+1): d(profile) × d(θ) points
            // to the right of the profile's direction, i.e. outward.
            let (a, b, c, d) = (at(lo, j), at(hi, j), at(hi, j + 1), at(lo, j + 1));
            if !hi.1 {
                m.faces.push([a, b, c]);
            }
            if !lo.1 {
                m.faces.push([a, c, d]);
            }
        }
    }
    m
}

/// A closed tube along the polyline `path` (m): rings of `ring` vertices with an elliptical
/// cross-section, flat caps at both ends (a centre vertex + fan).
///
/// `radii(t)` gives the semi-axes (along u, along v) at the path parameter t ∈ [0, 1]; the
/// frame (t, u, v = t × u) is parallel-transported from `u_hint` (orthogonalised against the
/// first tangent), so for a path in the xy plane with `u_hint` = +z, u stays +z.
fn tube(
    path: &[[f32; 3]],
    radii: &dyn Fn(f32) -> (f32, f32),
    u_hint: [f32; 3],
    ring: usize,
    region: Region,
) -> Mesh {
    let n = path.len();
    assert!(n >= 2 && ring >= 3);
    let tangent = |i: usize| normalize(sub(path[(i + 1).min(n - 1)], path[i.saturating_sub(1)]));
    let mut m = Mesh::empty();
    let t0 = tangent(0);
    let mut u = normalize(sub(u_hint, scale(t0, dot(u_hint, t0))));
    for (i, &p) in path.iter().enumerate() {
        let t = tangent(i);
        // Parallel transport: remove from u its component along the new tangent (a good
        // approximation for the small turns between consecutive samples).
        u = normalize(sub(u, scale(t, dot(u, t))));
        let v = cross(t, u);
        let (a, b) = radii(i as f32 / (n - 1) as f32);
        for j in 0..ring {
            let phi = TAU * j as f32 / ring as f32;
            let q = add(p, add(scale(u, a * phi.cos()), scale(v, b * phi.sin())));
            m.push(q, region, PART_BOTTOM);
        }
    }
    let r = ring as u32;
    for i in 0..n as u32 - 1 {
        for j in 0..r {
            let (j1, s0, s1) = ((j + 1) % r, i * r, (i + 1) * r);
            // Ring order runs counter-clockwise about t, so (around, along) is outward.
            m.faces.push([s0 + j, s0 + j1, s1 + j1]);
            m.faces.push([s0 + j, s1 + j1, s1 + j]);
        }
    }
    // Caps: the start faces −t, the end faces +t.
    let start = m.vertices.len() as u32;
    m.push(path[0], region, PART_BOTTOM);
    let end = start + 1;
    m.push(path[n - 1], region, PART_BOTTOM);
    let last = (n as u32 - 1) * r;
    for j in 0..r {
        let j1 = (j + 1) % r;
        m.faces.push([start, j1, j]);
        m.faces.push([end, last + j, last + j1]);
    }
    m
}

/// A cuboid with rounded edges and corners (radius `round`, m) centred at `centre` with
/// half-extents `half` (m; each > `round`).
///
/// Built from a surface lattice: each axis has `divisions` uniform steps across the flat part
/// and `round_steps` steps across each rounded band (spaced so the arc angles are uniform); a
/// lattice point p maps to c + round · (p − c)/|p − c| with c = p clamped to the flat core.
fn rounded_box(
    centre: [f32; 3],
    half: [f32; 3],
    round: f32,
    divisions: [usize; 3],
    round_steps: usize,
    region: Region,
    part: u8,
) -> Mesh {
    let core = half.map(|h| h - round);
    // Lattice coordinates per axis, relative to the centre.
    let coords: Vec<Vec<f32>> = (0..3)
        .map(|a| {
            let band: Vec<f32> = (1..=round_steps)
                .map(|k| core[a] + round * (FRAC_PI_4 * k as f32 / round_steps as f32).tan())
                .collect();
            let mut c: Vec<f32> = band.iter().rev().map(|x| -x).collect();
            c.extend(
                (0..=divisions[a])
                    .map(|k| -core[a] + 2.0 * core[a] * k as f32 / divisions[a] as f32),
            );
            c.extend(band);
            c
        })
        .collect();
    let dims = [coords[0].len(), coords[1].len(), coords[2].len()];
    let mut m = Mesh::empty();
    let mut id: HashMap<[usize; 3], u32> = HashMap::new();
    let mut vertex = |m: &mut Mesh, ijk: [usize; 3]| -> u32 {
        *id.entry(ijk).or_insert_with(|| {
            let p = [0, 1, 2].map(|a| coords[a][ijk[a]]);
            let c = [0, 1, 2].map(|a| p[a].clamp(-core[a], core[a]));
            let d = normalize(sub(p, c));
            let q = add(centre, add(c, scale(d, round)));
            m.push(q, region, part);
            m.vertices.len() as u32 - 1
        })
    };
    // Each face: normal axis a, the other two (b, c) in cyclic order so e_b × e_c = e_a.
    for a in 0..3 {
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for side in [0, dims[a] - 1] {
            for i in 0..dims[b] - 1 {
                for j in 0..dims[c] - 1 {
                    let mut q = [[0usize; 3]; 4];
                    for (k, (di, dj)) in [(0, 0), (1, 0), (1, 1), (0, 1)].into_iter().enumerate() {
                        q[k][a] = side;
                        q[k][b] = i + di;
                        q[k][c] = j + dj;
                    }
                    let mut v = q.map(|ijk| vertex(&mut m, ijk));
                    if side == 0 {
                        v.reverse(); // the −a face looks the other way
                    }
                    m.faces.push([v[0], v[1], v[2]]);
                    m.faces.push([v[0], v[2], v[3]]);
                }
            }
        }
    }
    m
}

/// Concatenates meshes; their components stay separate (no welding).
fn merge(parts: &[Mesh]) -> Mesh {
    let mut m = Mesh::empty();
    for p in parts {
        let base = m.vertices.len() as u32;
        m.vertices.extend_from_slice(&p.vertices);
        m.regions.extend_from_slice(&p.regions);
        m.parts.extend_from_slice(&p.parts);
        m.faces.extend(p.faces.iter().map(|f| f.map(|i| i + base)));
    }
    m
}

/// Small additions to [`Mesh`] used while building.
trait MeshBuild {
    fn empty() -> Self;
    fn push(&mut self, v: [f32; 3], region: Region, part: u8);
}

impl MeshBuild for Mesh {
    fn empty() -> Mesh {
        Mesh {
            vertices: Vec::new(),
            faces: Vec::new(),
            regions: Vec::new(),
            parts: Vec::new(),
        }
    }

    fn push(&mut self, v: [f32; 3], region: Region, part: u8) {
        self.vertices.push(v);
        self.regions.push(region);
        self.parts.push(part);
    }
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every procedural template with its category.
    fn all() -> Vec<(Category, Mesh, Option<Articulation>)> {
        Category::EPIC
            .iter()
            .chain(std::iter::once(&Category::Box))
            .map(|c| {
                let (m, a) = template_mesh(c).expect("a procedural template");
                (c.clone(), m, a)
            })
            .collect()
    }

    /// (min, max) corners of the vertices, optionally only those in `region`.
    fn bbox(m: &Mesh, region: Option<Region>) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for (v, &r) in m.vertices.iter().zip(&m.regions) {
            if region.is_none_or(|want| want == r) {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
        }
        (lo, hi)
    }

    /// Connected components (by shared vertices of faces): component id per vertex.
    fn components(m: &Mesh) -> (usize, Vec<usize>) {
        let n = m.vertices.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for f in &m.faces {
            for k in 1..3 {
                let (a, b) = (
                    find(&mut parent, f[0] as usize),
                    find(&mut parent, f[k] as usize),
                );
                parent[a] = b;
            }
        }
        let mut label = HashMap::new();
        let ids: Vec<usize> = (0..n)
            .map(|i| {
                let root = find(&mut parent, i);
                let next = label.len();
                *label.entry(root).or_insert(next)
            })
            .collect();
        (label.len(), ids)
    }

    /// Generalised winding number of the surface about `p` (1 inside, 0 outside).
    fn winding(m: &Mesh, p: [f32; 3]) -> f64 {
        let mut total = 0.0;
        for f in &m.faces {
            let [a, b, c] = f.map(|i| {
                let v = m.vertices[i as usize];
                [0, 1, 2].map(|k| v[k] as f64 - p[k] as f64)
            });
            let len = |x: [f64; 3]| (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
            let d = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
            let bc = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            let num = d(a, bc);
            let den =
                len(a) * len(b) * len(c) + d(a, b) * len(c) + d(a, c) * len(b) + d(b, c) * len(a);
            total += 2.0 * num.atan2(den);
        }
        total / (4.0 * std::f64::consts::PI)
    }

    #[test]
    fn custom_has_no_template() {
        assert!(template_mesh(&Category::Custom("teapot".into())).is_none());
    }

    #[test]
    fn every_template_is_closed_and_outward() {
        for (c, m, _) in all() {
            let report = closed_surface_report(&m);
            assert!(report.is_empty(), "{}: {report:?}", c.name());
            assert!(signed_volume(&m) > 0.0, "{}", c.name());
        }
    }

    #[test]
    fn no_degenerate_or_duplicate_faces_and_every_vertex_used() {
        for (c, m, _) in all() {
            let mut seen = std::collections::HashSet::new();
            let mut used = vec![false; m.vertices.len()];
            for f in &m.faces {
                assert!(face_area(&m, f) > 1e-10, "{}: tiny face {f:?}", c.name());
                let mut key = *f;
                key.sort_unstable();
                assert!(seen.insert(key), "{}: duplicate face {f:?}", c.name());
                for &i in f {
                    used[i as usize] = true;
                }
            }
            let unused = used.iter().filter(|&&u| !u).count();
            assert_eq!(unused, 0, "{}: {unused} unused vertices", c.name());
            assert_eq!(m.regions.len(), m.vertices.len());
            assert_eq!(m.parts.len(), m.vertices.len());
            assert!(m.vertices.iter().flatten().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn vertex_counts_are_in_range() {
        for (c, m, _) in all() {
            let n = m.vertices.len();
            assert!((400..=2000).contains(&n), "{}: {n} vertices", c.name());
        }
    }

    #[test]
    fn components_are_separate_closed_and_homogeneous() {
        for (c, m, _) in all() {
            let expected = match c {
                Category::Mug | Category::Pan | Category::Saucepan | Category::Box => 2,
                _ => 1,
            };
            let (count, ids) = components(&m);
            assert_eq!(count, expected, "{}: components", c.name());
            for k in 0..count {
                let sub = Mesh {
                    faces: m
                        .faces
                        .iter()
                        .filter(|f| ids[f[0] as usize] == k)
                        .copied()
                        .collect(),
                    ..m.clone()
                };
                let report = closed_surface_report(&sub);
                assert!(report.is_empty(), "{} component {k}: {report:?}", c.name());
                let regions: std::collections::HashSet<_> = (0..m.vertices.len())
                    .filter(|&i| ids[i] == k)
                    .map(|i| (m.regions[i], m.parts[i]))
                    .collect();
                assert_eq!(regions.len(), 1, "{} component {k}: {regions:?}", c.name());
            }
        }
    }

    #[test]
    fn regions_and_parts() {
        for (c, m, a) in all() {
            let has = |r: Region| m.regions.contains(&r);
            let handle = matches!(c, Category::Mug | Category::Pan | Category::Saucepan);
            assert_eq!(has(Region::Handle), handle, "{}", c.name());
            assert_eq!(has(Region::Lid), c == Category::Box, "{}", c.name());
            assert_eq!(a.is_some(), c == Category::Box, "{}", c.name());
            for (&r, &p) in m.regions.iter().zip(&m.parts) {
                let want = if r == Region::Lid {
                    PART_TOP
                } else {
                    PART_BOTTOM
                };
                assert_eq!(p, want, "{}", c.name());
            }
            if handle {
                // The handle is on the +x side and reaches farthest in +x.
                let (hlo, hhi) = bbox(&m, Some(Region::Handle));
                let (_, bhi) = bbox(&m, Some(Region::Body));
                assert!(hlo[0] > 0.0 && hhi[0] > bhi[0], "{}", c.name());
                assert!(
                    hlo[2] > -0.02 && hhi[2] < 0.02,
                    "{}: handle not at z = 0",
                    c.name()
                );
            }
        }
    }

    #[test]
    fn sizes_match_typical_objects() {
        for (c, m, _) in all() {
            // Overall (x, y, z) extents, metres.
            let want = match c {
                Category::Mug => [0.12, 0.095, 0.085],
                Category::Pan => [0.60, 0.07, 0.28],
                Category::Glass => [0.075, 0.13, 0.075],
                Category::Cup => [0.08, 0.10, 0.08],
                Category::Saucepan => [0.36, 0.10, 0.18],
                Category::Bottle => [0.07, 0.21, 0.07],
                Category::Plate => [0.20, 0.015, 0.20],
                Category::Bowl => [0.16, 0.07, 0.16],
                Category::Can => [0.066, 0.122, 0.066],
                Category::Box => [0.16, 0.10, 0.10],
                Category::Custom(_) => unreachable!(),
            };
            let (lo, hi) = bbox(&m, None);
            for k in 0..3 {
                let got = hi[k] - lo[k];
                assert!(
                    (got - want[k]).abs() <= 0.15 * want[k],
                    "{} axis {k}: {got} vs {}",
                    c.name(),
                    want[k]
                );
            }
            assert!(lo[1].abs() < 1e-6, "{}: base at y = {}", c.name(), lo[1]);
            // The body is centred on the y axis.
            let (blo, bhi) = bbox(&m, Some(Region::Body));
            assert!(
                (blo[0] + bhi[0]).abs() < 1e-3 && (blo[2] + bhi[2]).abs() < 1e-3,
                "{}",
                c.name()
            );
        }
        // The pan body is ⌀0.28 at the rim; the saucepan body ⌀0.18.
        for (c, d) in [
            (Category::Pan, 0.28),
            (Category::Saucepan, 0.18),
            (Category::Mug, 0.085),
        ] {
            let (m, _) = template_mesh(&c).unwrap();
            let (lo, hi) = bbox(&m, Some(Region::Body));
            assert!((hi[0] - lo[0] - d).abs() < 0.05 * d, "{}", c.name());
        }
    }

    #[test]
    fn glass_and_cup_taper() {
        for (c, bottom, top) in [(Category::Glass, 0.06, 0.075), (Category::Cup, 0.055, 0.08)] {
            let (m, _) = template_mesh(&c).unwrap();
            let (_, hi) = bbox(&m, None);
            let diameter_near = |y0: f32, y1: f32| {
                2.0 * m
                    .vertices
                    .iter()
                    .filter(|v| v[1] >= y0 && v[1] <= y1)
                    .map(|v| (v[0] * v[0] + v[2] * v[2]).sqrt())
                    .fold(0.0f32, f32::max)
            };
            let b = diameter_near(0.0, 0.002);
            let t = diameter_near(hi[1] - 0.003, hi[1]);
            assert!(
                (b - bottom).abs() < 0.1 * bottom,
                "{}: bottom ⌀{b}",
                c.name()
            );
            assert!((t - top).abs() < 0.1 * top, "{}: top ⌀{t}", c.name());
        }
    }

    #[test]
    fn vessels_are_shells_with_an_open_cavity() {
        // (category, points inside the material, points in the cavity / outside), metres.
        type Case = (Category, Vec<[f32; 3]>, Vec<[f32; 3]>);
        let cases: Vec<Case> = vec![
            (
                Category::Mug,
                vec![
                    [-0.0405, 0.05, 0.0],
                    [0.0, 0.0035, 0.0],
                    [0.0715, 0.05, 0.0],
                ],
                vec![[0.0, 0.05, 0.0], [0.0, 0.09, 0.0], [0.05, 0.05, 0.0]],
            ),
            (
                Category::Pan,
                vec![[0.0, 0.0025, 0.0], [0.3, 0.052, 0.0]],
                vec![[0.0, 0.03, 0.0], [0.05, 0.01, 0.0]],
            ),
            (
                Category::Glass,
                vec![[-0.0325, 0.065, 0.0], [0.0, 0.005, 0.0]],
                vec![[0.0, 0.065, 0.0], [0.0, 0.125, 0.0]],
            ),
            (
                Category::Cup,
                vec![[-0.03275, 0.05, 0.0], [0.0, 0.0015, 0.0]],
                vec![[0.0, 0.05, 0.0], [0.0, 0.095, 0.0]],
            ),
            (
                Category::Saucepan,
                vec![[-0.088, 0.05, 0.0], [0.0, 0.0025, 0.0], [0.2, 0.09, 0.0]],
                vec![[0.0, 0.05, 0.0], [0.0, 0.095, 0.0]],
            ),
            (
                Category::Bowl,
                vec![[0.0, 0.0045, 0.0], [-0.078, 0.068, 0.0]],
                vec![[0.0, 0.04, 0.0], [0.0, 0.068, 0.0]],
            ),
            (
                Category::Plate,
                vec![[0.0, 0.00175, 0.0], [-0.09825, 0.01325, 0.0]],
                vec![[0.0, 0.008, 0.0], [0.09, 0.003, 0.0]],
            ),
            (
                Category::Bottle,
                vec![[0.0, 0.1, 0.0], [0.0, 0.18, 0.0], [0.0, 0.205, 0.0]],
                vec![[0.02, 0.18, 0.0], [0.0, 0.215, 0.0]],
            ),
            (
                Category::Can,
                vec![[0.0, 0.06, 0.0], [0.032, 0.06, 0.0]],
                vec![[0.0, 0.12, 0.0], [0.034, 0.06, 0.0]],
            ),
            (
                Category::Box,
                vec![[0.0, 0.045, 0.0], [0.0, 0.095, 0.0]],
                vec![[0.0, 0.11, 0.0], [0.09, 0.05, 0.0]],
            ),
        ];
        for (c, inside, outside) in cases {
            let (m, _) = template_mesh(&c).unwrap();
            for p in inside {
                let w = winding(&m, p);
                assert!((w - 1.0).abs() < 1e-3, "{} {p:?}: winding {w}", c.name());
            }
            for p in outside {
                let w = winding(&m, p);
                assert!(w.abs() < 1e-3, "{} {p:?}: winding {w}", c.name());
            }
        }
    }

    #[test]
    fn box_lid_opens_with_a_positive_angle() {
        let (m, a) = template_mesh(&Category::Box).unwrap();
        let a = a.unwrap();
        assert_eq!(a.axis, [0.0, 0.0, -1.0]);
        // The pivot lies on the lid's edge at +x (its underside).
        let (llo, lhi) = bbox(&m, Some(Region::Lid));
        assert!((a.pivot[0] - lhi[0]).abs() < 1e-4 && (a.pivot[1] - llo[1]).abs() < 1e-4);
        assert_eq!(a.pivot[2], 0.0);
        // Rotation about [0, 0, −1] by θ is R_z(−θ) about the pivot.
        let theta = 0.5f32;
        let (s, c) = (-theta).sin_cos();
        let rot = |v: [f32; 3]| {
            let (x, y) = (v[0] - a.pivot[0], v[1] - a.pivot[1]);
            [a.pivot[0] + c * x - s * y, a.pivot[1] + s * x + c * y, v[2]]
        };
        let lid: Vec<[f32; 3]> = (0..m.vertices.len())
            .filter(|&i| m.parts[i] == PART_TOP)
            .map(|i| m.vertices[i])
            .collect();
        let far = lid
            .iter()
            .copied()
            .fold(lid[0], |b, v| if v[0] < b[0] { v } else { b });
        assert!(rot(far)[1] > far[1] + 0.05, "the lid's far edge must rise");
        // No lid vertex goes below the box top when opened.
        assert!(lid.iter().all(|&v| rot(v)[1] >= a.pivot[1] - 1e-4));
    }

    #[test]
    fn report_finds_problems() {
        let (good, _) = template_mesh(&Category::Can).unwrap();
        assert!(closed_surface_report(&good).is_empty());
        let has = |m: &Mesh, what: &str| closed_surface_report(m).iter().any(|p| p.contains(what));
        let mut open = good.clone();
        open.faces.pop();
        assert!(has(&open, "open"));
        let mut flipped = good.clone();
        flipped.faces[0].swap(1, 2);
        assert!(has(&flipped, "inconsistently"));
        let mut inverted = good.clone();
        inverted.faces.iter_mut().for_each(|f| f.swap(1, 2));
        assert!(has(&inverted, "volume"));
        assert!(!has(&inverted, "inconsistently"));
        let mut doubled = good.clone();
        doubled.faces.extend(good.faces.clone());
        assert!(has(&doubled, "non-manifold"));
        let mut degenerate = good.clone();
        degenerate.faces[0] = [0, 0, 1];
        assert!(has(&degenerate, "degenerate"));
        let mut bad = good.clone();
        bad.faces[0][0] = 1_000_000;
        assert!(has(&bad, "refer past"));
    }

    #[test]
    fn deterministic_and_fast() {
        for c in Category::EPIC.iter().chain(std::iter::once(&Category::Box)) {
            let start = std::time::Instant::now();
            let (a, ha) = template_mesh(c).unwrap();
            let elapsed = start.elapsed();
            let (b, hb) = template_mesh(c).unwrap();
            assert_eq!(a.vertices, b.vertices);
            assert_eq!(a.faces, b.faces);
            assert_eq!(a.regions, b.regions);
            assert_eq!(ha, hb);
            // Release builds must be well under 20 ms; debug builds get slack.
            let limit = if cfg!(debug_assertions) { 500 } else { 20 };
            assert!(elapsed.as_millis() < limit, "{}: {elapsed:?}", c.name());
        }
    }
}
