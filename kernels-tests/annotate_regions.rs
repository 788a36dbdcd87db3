//! The hand's contact regions, vertex painting with the geodesic brush, and EPIC-Contact's
//! per-region files (`annotate::regions`, `annotate::paint`), on the synthetic hand and on
//! planes whose answer is analytic.

use crate::annotate_transfer::grid;
use hopgpu::annotate::paint::{Brush, BrushMode, Painting};
use hopgpu::annotate::regions::{BodyParts, HandRegions, Region, REGIONS};
use hopgpu::annotate::surface::Surface;
use hopgpu::hand::dense::{DenseHand, NUM_DENSE_VERTS};
use hopgpu::hand::model::{FINGERTIP_VERTS, NUM_JOINTS, NUM_VERTS};
use hopgpu::hand::{synthetic_hand, Side};

struct Hand {
    surface: Surface,
    dense: DenseHand,
    regions: HandRegions,
    weights: Vec<f32>,
}

fn hand(side: Side) -> Hand {
    let model = synthetic_hand(side);
    let dense = DenseHand::new(&model).unwrap();
    let positions = dense.pose(&model.v_template).unwrap();
    let surface = Surface::new("dense hand", &positions, &dense.faces).unwrap();
    let regions = HandRegions::from_weights(&model.weights, &dense).unwrap();
    Hand {
        surface,
        dense,
        regions,
        weights: model.weights,
    }
}

#[test]
fn regions_follow_the_skinning_weights() {
    for side in [Side::Right, Side::Left] {
        let h = hand(side);
        assert_eq!(h.regions.of_vertex.len(), NUM_DENSE_VERTS);
        // A vertex skinned more than half to one joint is in that joint's region, whatever
        // the other weights: the region's sum is over a half.
        let mut checked = 0;
        for v in 0..NUM_VERTS {
            let row = &h.weights[v * NUM_JOINTS..(v + 1) * NUM_JOINTS];
            if let Some(j) = (0..NUM_JOINTS).find(|&j| row[j] > 0.5) {
                assert_eq!(h.regions.of_vertex[v], Region::of_joint(j), "vertex {v}");
                checked += 1;
            }
        }
        assert!(checked > NUM_VERTS / 2, "{checked}");
        // A midpoint between two vertices both skinned over half to the same region's joints
        // belongs to that region too.
        let over_half = |v: usize, r: Region| {
            let row = &h.weights[v * NUM_JOINTS..(v + 1) * NUM_JOINTS];
            (0..NUM_JOINTS)
                .filter(|&j| Region::of_joint(j) == r)
                .map(|j| row[j])
                .sum::<f32>()
                > 0.5
        };
        for (e, &[a, b]) in h.dense.edges.iter().enumerate() {
            for r in REGIONS {
                if over_half(a as usize, r) && over_half(b as usize, r) {
                    assert_eq!(h.regions.of_vertex[NUM_VERTS + e], r, "edge {e}");
                }
            }
        }
        // The fingertips: thumb first, then the four fingers.
        assert_eq!(h.regions.of_vertex[FINGERTIP_VERTS[0]], Region::Thumb);
        for &t in &FINGERTIP_VERTS[1..] {
            assert_eq!(h.regions.of_vertex[t], Region::Fingers);
        }
        for r in REGIONS {
            assert!(h.regions.vertices(r).len() > 300, "{r:?}");
        }
    }
}

#[test]
fn the_brush_paints_a_geodesic_disc_on_a_plane() {
    // Jittered, so that no vertex sits on the rim; on a plane the geodesic disc is the
    // Euclidean one.
    let plane = grid(25, 0.002, 0.3, false);
    let centre = plane.snap([0.0013, -0.0009, 0.0], 1e-9).unwrap();
    let c = plane.position(&centre);
    let mut p = Painting::new(plane.vertices.len());
    for radius in [0.0071, 0.0153] {
        let brush = Brush {
            centre,
            radius,
            mode: BrushMode::Add,
            region: None,
        };
        p.apply(&plane, None, &brush).unwrap();
        let want: Vec<u32> = (0..plane.vertices.len() as u32)
            .filter(|&v| {
                let x = plane.vertices[v as usize];
                (x[0] - c[0]).hypot(x[1] - c[1]) <= radius
            })
            .collect();
        assert_eq!(p.vertices(), want, "radius {radius}");
    }
    // Erasing a smaller disc leaves the ring.
    let erased = p
        .apply(
            &plane,
            None,
            &Brush {
                centre,
                radius: 0.0071,
                mode: BrushMode::Erase,
                region: None,
            },
        )
        .unwrap();
    assert!(erased > 30, "{erased}");
    for v in p.vertices() {
        let x = plane.vertices[v as usize];
        let d = (x[0] - c[0]).hypot(x[1] - c[1]);
        assert!(d > 0.0071 && d <= 0.0153, "vertex {v} at {d}");
    }
}

#[test]
fn a_brush_restricted_to_a_region_changes_only_that_region() {
    let h = hand(Side::Right);
    let centre = h.surface.vertex_point(FINGERTIP_VERTS[0] as u32).unwrap();
    let stroke = |region| Brush {
        centre,
        radius: 0.06,
        mode: BrushMode::Add,
        region,
    };
    let mut free = Painting::new(NUM_DENSE_VERTS);
    free.apply(&h.surface, None, &stroke(None)).unwrap();
    let mut thumb_only = Painting::new(NUM_DENSE_VERTS);
    thumb_only
        .apply(&h.surface, Some(&h.regions), &stroke(Some(Region::Thumb)))
        .unwrap();
    let parts = free.to_bodyparts(&h.regions).unwrap();
    // 6 cm from the thumb's tip reaches past the thumb.
    assert!(!parts.get(Region::Palm).is_empty() || !parts.get(Region::Fingers).is_empty());
    assert_eq!(thumb_only.vertices(), parts.get(Region::Thumb));
    assert_eq!(
        thumb_only.selection(&h.regions, Region::Thumb).unwrap(),
        parts.get(Region::Thumb)
    );
    assert!(thumb_only
        .selection(&h.regions, Region::Palm)
        .unwrap()
        .is_empty());
    let e = free
        .apply(&h.surface, None, &stroke(Some(Region::Palm)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no hand regions were given"), "{e}");
    let mut bad = stroke(None);
    bad.radius = -1.0;
    let e = free.apply(&h.surface, None, &bad).unwrap_err().to_string();
    assert!(e.contains("brush radius -1"), "{e}");
    let e = Painting::new(10)
        .apply(&h.surface, None, &stroke(None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("[10]") && e.contains("[3106]"), "{e}");
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hopgpu-annotate-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn bodyparts_and_sparse_files_round_trip() {
    let h = hand(Side::Left);
    let mut p = Painting::new(NUM_DENSE_VERTS);
    for v in [FINGERTIP_VERTS[0], FINGERTIP_VERTS[2], 5] {
        let centre = h.surface.vertex_point(v as u32).unwrap();
        let brush = Brush {
            centre,
            radius: 0.012,
            mode: BrushMode::Add,
            region: None,
        };
        p.apply(&h.surface, None, &brush).unwrap();
    }
    let parts = p.to_bodyparts(&h.regions).unwrap();
    assert!(
        REGIONS.iter().all(|r| !parts.get(*r).is_empty()),
        "{parts:?}"
    );
    let dir = tmp("files");
    let path = dir.join("contact_vertices_bodyparts.json");
    parts.write(&path).unwrap();
    let back = BodyParts::load(&path, NUM_DENSE_VERTS).unwrap();
    assert_eq!(back, parts);
    assert_eq!(Painting::from_bodyparts(NUM_DENSE_VERTS, &back).unwrap(), p);
    // The sparse image: every dense vertex's MANO vertex, per region, sorted and distinct.
    let sparse = parts.to_sparse(&h.dense.dense_to_sparse).unwrap();
    for r in REGIONS {
        let mut want: Vec<u32> = parts
            .get(r)
            .iter()
            .map(|&d| h.dense.dense_to_sparse[d as usize])
            .collect();
        want.sort_unstable();
        want.dedup();
        assert_eq!(sparse.get(r), want.as_slice());
        assert!(want.iter().all(|&m| (m as usize) < NUM_VERTS));
    }
    let spath = dir.join("contact_vertices_sparse.json");
    sparse.write(&spath).unwrap();
    assert_eq!(BodyParts::load(&spath, NUM_VERTS).unwrap(), sparse);
    std::fs::remove_dir_all(&dir).ok();
    // A complete segmentation in bodyparts form gives the regions back.
    let seg = h
        .regions
        .split(&(0..NUM_DENSE_VERTS as u32).collect::<Vec<_>>())
        .unwrap();
    assert_eq!(HandRegions::from_bodyparts(&seg).unwrap(), h.regions);
}

#[test]
fn bad_contact_files_name_the_field() {
    let parse = |t: &str| {
        BodyParts::parse("b.json", t, NUM_DENSE_VERTS)
            .unwrap_err()
            .to_string()
    };
    for (text, want) in [
        (
            r#"{"thumb": [1, 3106]}"#,
            "`thumb[1]` = 3106 is past the 3106 vertices",
        ),
        (r#"{"thumbs": []}"#, "unknown region `thumbs`"),
        (r#"{"palm": [1, -2]}"#, "`palm[1]` = -2 is not a vertex id"),
        (r#"{"palm": [1.5]}"#, "`palm[0]` = 1.5 is not a vertex id"),
        (r#"{"palm": 5}"#, "`palm` is not a list"),
        (r#"[1, 2]"#, "expected an object"),
        (
            r#"{"palm": [4], "thumb": [4]}"#,
            "`thumb[0]` = 4 is also listed under `palm`",
        ),
        (r#"{"palm": [4"#, "not JSON"),
    ] {
        let e = parse(text);
        assert!(e.contains(want) && e.contains("b.json"), "{want}: {e}");
    }
    // A sparse file's MANO vertex may be under two regions (the image of two dense vertices).
    let s = BodyParts::parse("s.json", r#"{"palm": [4, 9], "thumb": [4]}"#, NUM_VERTS).unwrap();
    assert_eq!(
        (s.get(Region::Palm), s.get(Region::Thumb)),
        (&[4, 9][..], &[4][..])
    );
    let e = BodyParts::parse("s.json", r#"{"fingers": [778]}"#, NUM_VERTS)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`fingers[0]` = 778 is past the 778 vertices"),
        "{e}"
    );
    // Missing regions are empty.
    let b = BodyParts::parse("b.json", r#"{"palm": [9, 3, 9]}"#, NUM_DENSE_VERTS).unwrap();
    assert_eq!(
        (b.get(Region::Palm), b.get(Region::Thumb)),
        (&[3, 9][..], &[][..])
    );
    let e = b.to_sparse(&[0; 10]).unwrap_err().to_string();
    assert!(e.contains("[3106]") && e.contains("[10]"), "{e}");
    let e = HandRegions::from_bodyparts(&b).unwrap_err().to_string();
    assert!(
        e.contains("3104 of the 3106 dense vertices are in no region"),
        "{e}"
    );
    let e = HandRegions::from_labels(vec![Region::Palm; 778])
        .unwrap_err()
        .to_string();
    assert!(e.contains("[3106]") && e.contains("[778]"), "{e}");
    let h = hand(Side::Right);
    let e = HandRegions::from_weights(&h.weights[..100], &h.dense)
        .unwrap_err()
        .to_string();
    assert!(e.contains("skinning weights"), "{e}");
    let e = Painting::from_vertices(NUM_DENSE_VERTS, &[1, 4000])
        .unwrap_err()
        .to_string();
    assert!(e.contains("[1] = 4000 is past the 3106"), "{e}");
}
