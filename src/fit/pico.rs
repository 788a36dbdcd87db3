//! Contacts in the PICO format that EPIC-Contact and published EC-fit use
//! (`corresponding_contacts.json`), read exactly as EC-fit reads them:
//!
//! ```json
//! {"data": [{"name": "humanShape<region>", "contactPoints": ["v 1234", ...]},
//!           {"name": "objShape<region>",   "contactPoints": ["f 17 0.2 0.3 0.5", ...]}]}
//! ```
//!
//! * Hand points are `v <id>`, an id of the 3106-vertex dense hand.
//! * Object points are `f <face> b0 b1 b2` — the point `b0·A + b1·B + (1 − b0 − b1)·C` of the
//!   face's corners (EC-fit ignores `b2` and so does this reader) — or `v <id>`, an object
//!   vertex. `e …` (edge) points are an error, as in EC-fit.
//! * A region named `humanShapeX` pairs with `objShapeX`; a region without its partner, and a
//!   pair whose object region is empty, is dropped (EC-fit drops them silently; here each drop
//!   is reported in [`PicoContacts::dropped`]). The paired regions must have as many points
//!   on both sides.
//! * Pairing, as in EC-fit: the hand points of all kept `humanShape…` regions in file order,
//!   and the object points of all kept `objShape…` regions in file order, matched one to one.
//!   When the two sides list their regions in different orders this pairs points of different
//!   regions; EC-fit does so, and this reader does too, with a warning.

use std::path::Path;

use super::sample::Contact;
use crate::error::{Error, Result};
use crate::hand::dense::NUM_DENSE_VERTS;

/// Contacts read from a PICO file.
#[derive(Clone, Debug, PartialEq)]
pub struct PicoContacts {
    /// The pairs, in EC-fit's order.
    pub contacts: Vec<Contact>,
    /// Regions dropped and why (unpaired, or an empty object region).
    pub dropped: Vec<String>,
    /// Suspicious but accepted, e.g. regions listed in different orders on the two sides.
    pub warnings: Vec<String>,
}

#[derive(serde::Deserialize)]
struct File {
    data: Vec<Region>,
}

#[derive(serde::Deserialize)]
#[serde(rename_all = "camelCase")]
struct Region {
    name: String,
    contact_points: Vec<String>,
}

/// Reads `path` against an object of `faces` (vertex ids of each face) and `vertices`.
pub fn load(path: &Path, faces: &[[u32; 3]], vertices: usize) -> Result<PicoContacts> {
    let text = crate::io::read_text(path, crate::io::MAX_JSON_FILE_BYTES)?;
    parse(&path.display().to_string(), &text, faces, vertices)
}

/// Parses PICO JSON text; `source` names it in errors.
pub fn parse(
    source: &str,
    text: &str,
    faces: &[[u32; 3]],
    vertices: usize,
) -> Result<PicoContacts> {
    let bad = |m: String| Error::format(source, format!("PICO contacts: {m}"));
    let file: File =
        serde_json::from_str(text).map_err(|e| bad(format!("not a PICO contact file: {e}")))?;
    let names: Vec<&str> = file.data.iter().map(|r| r.name.as_str()).collect();
    let has = |n: &str| names.contains(&n);
    let mut dropped = Vec::new();
    let mut keep = vec![true; file.data.len()];
    for (i, r) in file.data.iter().enumerate() {
        let partner = if let Some(region) = r.name.strip_prefix("human") {
            format!("obj{region}")
        } else if let Some(region) = r.name.strip_prefix("obj") {
            format!("human{region}")
        } else {
            continue;
        };
        if !has(&partner) {
            keep[i] = false;
            dropped.push(format!("`{}`: no `{partner}` to pair with", r.name));
        }
    }
    // A pair whose object region is empty goes, both halves.
    for (i, r) in file.data.iter().enumerate() {
        if keep[i] && r.name.starts_with("obj") && r.contact_points.is_empty() {
            let partner = format!("human{}", &r.name[3..]);
            for (j, s) in file.data.iter().enumerate() {
                if s.name == r.name || s.name == partner {
                    keep[j] = false;
                }
            }
            dropped.push(format!(
                "`{}` and `{partner}`: the object region is empty",
                r.name
            ));
        }
    }
    let kept: Vec<&Region> = file
        .data
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(r, _)| r)
        .collect();
    let mut warnings = Vec::new();
    for r in kept.iter().filter(|r| r.name.starts_with("human")) {
        let partner = format!("obj{}", &r.name[5..]);
        let n_obj: usize = kept
            .iter()
            .filter(|s| s.name == partner)
            .map(|s| s.contact_points.len())
            .sum();
        let n_hand: usize = kept
            .iter()
            .filter(|s| s.name == r.name)
            .map(|s| s.contact_points.len())
            .sum();
        if n_obj != n_hand {
            return Err(bad(format!(
                "`{}` has {n_hand} points but `{partner}` has {n_obj}",
                r.name
            )));
        }
    }
    let hand_order: Vec<&str> = kept
        .iter()
        .filter_map(|r| r.name.strip_prefix("humanShape"))
        .collect();
    let obj_order: Vec<&str> = kept
        .iter()
        .filter_map(|r| r.name.strip_prefix("objShape"))
        .collect();
    if hand_order != obj_order {
        warnings.push(format!(
            "hand regions {hand_order:?} and object regions {obj_order:?} are listed in different \
             orders; points are paired in file order, as published EC-fit pairs them"
        ));
    }
    let mut hand = Vec::new();
    let mut object = Vec::new();
    for r in &kept {
        if r.name.starts_with("humanShape") {
            for (k, p) in r.contact_points.iter().enumerate() {
                let at = || format!("`{}` point {k} `{p}`", r.name);
                let t: Vec<&str> = p.split_whitespace().collect();
                match t.as_slice() {
                    ["v", id] => {
                        let id: u32 = id
                            .parse()
                            .map_err(|_| bad(format!("{}: bad vertex id", at())))?;
                        if id as usize >= NUM_DENSE_VERTS {
                            return Err(bad(format!(
                                "{}: vertex {id} is past the {NUM_DENSE_VERTS} dense-hand vertices",
                                at()
                            )));
                        }
                        hand.push(id);
                    }
                    _ => return Err(bad(format!("{}: hand points are `v <dense id>`", at()))),
                }
            }
        } else if r.name.starts_with("objShape") {
            for (k, p) in r.contact_points.iter().enumerate() {
                let at = || format!("`{}` point {k} `{p}`", r.name);
                let t: Vec<&str> = p.split_whitespace().collect();
                let contact = match t.as_slice() {
                    ["f", face, b0, b1, _] | ["f", face, b0, b1] => {
                        let face: u32 = face
                            .parse()
                            .map_err(|_| bad(format!("{}: bad face", at())))?;
                        let b: [f32; 2] = [b0, b1].map(|s| s.parse::<f32>().unwrap_or(f32::NAN));
                        if face as usize >= faces.len() {
                            return Err(bad(format!(
                                "{}: face {face} is past the object's {} faces",
                                at(),
                                faces.len()
                            )));
                        }
                        let b2 = 1.0 - b[0] - b[1];
                        if !b
                            .iter()
                            .chain([&b2])
                            .all(|x| x.is_finite() && (-1e-4..=1.0001).contains(x))
                        {
                            return Err(bad(format!(
                                "{}: b0, b1 and 1 − b0 − b1 must lie in [0, 1]",
                                at()
                            )));
                        }
                        (face, b)
                    }
                    ["v", id] => {
                        let id: u32 = id
                            .parse()
                            .map_err(|_| bad(format!("{}: bad vertex id", at())))?;
                        if id as usize >= vertices {
                            return Err(bad(format!(
                                "{}: vertex {id} is past the object's {vertices} vertices",
                                at()
                            )));
                        }
                        // The vertex as a corner of the first face that has it.
                        faces
                            .iter()
                            .enumerate()
                            .find_map(|(f, t)| {
                                t.iter().position(|&c| c == id).map(|c| {
                                    let b = match c {
                                        0 => [1.0, 0.0],
                                        1 => [0.0, 1.0],
                                        _ => [0.0, 0.0],
                                    };
                                    (f as u32, b)
                                })
                            })
                            .ok_or_else(|| bad(format!("{}: vertex {id} is in no face", at())))?
                    }
                    ["e", ..] => {
                        return Err(bad(format!(
                            "{}: edge contact points are not supported (published EC-fit \
                             refuses them too); use `f <face> b0 b1 b2` or `v <id>`",
                            at()
                        )))
                    }
                    _ => {
                        return Err(bad(format!(
                            "{}: object points are `f <face> b0 b1 b2` or `v <id>`",
                            at()
                        )))
                    }
                };
                object.push(contact);
            }
        }
    }
    if hand.len() != object.len() {
        return Err(bad(format!(
            "{} hand points but {} object points after pairing regions",
            hand.len(),
            object.len()
        )));
    }
    if hand.is_empty() {
        return Err(bad("no contact pair is left after pairing regions".into()));
    }
    let contacts = hand
        .into_iter()
        .zip(object)
        .map(|(hand_vertex, (face, bary))| Contact {
            hand_vertex,
            face,
            bary,
        })
        .collect();
    Ok(PicoContacts {
        contacts,
        dropped,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles over four vertices.
    const FACES: [[u32; 3]; 2] = [[0, 1, 2], [0, 2, 3]];

    fn read(json: &str) -> Result<PicoContacts> {
        parse("c.json", json, &FACES, 4)
    }

    #[test]
    fn regions_pair_by_name_and_points_in_file_order_as_ecfit_does() {
        let r = read(
            r#"{"data": [
                {"name": "humanShapeThumb", "contactPoints": ["v 10", "v 11"]},
                {"name": "humanShapePalm", "contactPoints": ["v 3000"]},
                {"name": "humanShapeLonely", "contactPoints": ["v 5"]},
                {"name": "objShapeThumb", "contactPoints": ["f 0 0.2 0.3 0.9", "v 3"]},
                {"name": "objShapePalm", "contactPoints": ["f 1 1 0 0"]},
                {"name": "objShapeEmpty", "contactPoints": []},
                {"name": "humanShapeEmpty", "contactPoints": ["v 7"]}
            ]}"#,
        )
        .unwrap();
        let c = |hand_vertex, face, bary| Contact {
            hand_vertex,
            face,
            bary,
        };
        // b2 (0.9) is ignored: the third weight is 1 − 0.2 − 0.3. Object vertex 3 is the
        // third corner of face 1.
        assert_eq!(
            r.contacts,
            [
                c(10, 0, [0.2, 0.3]),
                c(11, 1, [0.0, 0.0]),
                c(3000, 1, [1.0, 0.0])
            ]
        );
        assert_eq!(r.dropped.len(), 2, "{:?}", r.dropped);
        assert!(r.dropped[0].contains("humanShapeLonely"));
        assert!(r.dropped[1].contains("objShapeEmpty"));
        assert!(r.warnings.is_empty());
    }

    #[test]
    fn regions_listed_in_other_orders_pair_in_file_order_with_a_warning() {
        let r = read(
            r#"{"data": [
                {"name": "humanShapeA", "contactPoints": ["v 1"]},
                {"name": "humanShapeB", "contactPoints": ["v 2"]},
                {"name": "objShapeB", "contactPoints": ["f 1 0.5 0.5 0"]},
                {"name": "objShapeA", "contactPoints": ["f 0 0.5 0.5 0"]}
            ]}"#,
        )
        .unwrap();
        assert_eq!((r.contacts[0].hand_vertex, r.contacts[0].face), (1, 1));
        assert!(
            r.warnings[0].contains("different orders"),
            "{:?}",
            r.warnings
        );
    }

    #[test]
    fn bad_contacts_name_the_region_and_point() {
        let one = |h: &str, o: &str| {
            read(&format!(
                r#"{{"data": [{{"name": "humanShapeA", "contactPoints": [{h}]}},
                              {{"name": "objShapeA", "contactPoints": [{o}]}}]}}"#
            ))
            .unwrap_err()
            .to_string()
        };
        for (h, o, want) in [
            (
                r#""v 1""#,
                r#""e 0 1 0.5""#,
                "edge contact points are not supported",
            ),
            (
                r#""v 3106""#,
                r#""f 0 0 0 1""#,
                "past the 3106 dense-hand vertices",
            ),
            (
                r#""v 1""#,
                r#""f 2 0 0 1""#,
                "face 2 is past the object's 2 faces",
            ),
            (r#""v 1""#, r#""f 0 0.9 0.9 0""#, "must lie in [0, 1]"),
            (
                r#""v 1""#,
                r#""v 9""#,
                "vertex 9 is past the object's 4 vertices",
            ),
            (
                r#""v 1", "v 2""#,
                r#""f 0 0 0 1""#,
                "has 2 points but `objShapeA` has 1",
            ),
            (
                r#""f 1 0 0 1""#,
                r#""f 0 0 0 1""#,
                "hand points are `v <dense id>`",
            ),
        ] {
            let e = one(h, o);
            assert!(e.contains(want) && e.contains("c.json"), "{want}: {e}");
        }
        assert!(read("[]")
            .unwrap_err()
            .to_string()
            .contains("not a PICO contact file"));
        let e = read(r#"{"data": [{"name": "humanShapeA", "contactPoints": ["v 1"]}]}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no contact pair"), "{e}");
    }
}
