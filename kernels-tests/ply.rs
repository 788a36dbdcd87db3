//! PLY meshes written by trimesh (binary and ASCII) and by hand (big-endian, doubles, quads,
//! extra properties and elements): kernels-tests/meshes/, made by make_ply_fixtures.py there.

use std::path::PathBuf;

use hopgpu::io::ply;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/meshes")
        .join(name)
}

fn expected(which: &str) -> (Vec<f64>, Vec<u32>) {
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("expected.json")).unwrap()).unwrap();
    let v = j[which]["vertices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let f = j[which]["faces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u32)
        .collect();
    (v, f)
}

fn flat(m: &ply::PlyMesh) -> (Vec<f64>, Vec<u32>) {
    (
        m.vertices.iter().flatten().map(|&x| x as f64).collect(),
        m.faces.iter().flatten().copied().collect(),
    )
}

#[test]
fn trimesh_binary_and_ascii_and_a_big_endian_quad_file_read_as_written() {
    let (wv, wf) = expected("sphere");
    let (v, f) = flat(&ply::load(fixture("sphere_binary.ply")).unwrap());
    assert_eq!((v.len(), f.len()), (42 * 3, 80 * 3));
    assert_eq!(v, wv, "binary vertices are bit-exact");
    assert_eq!(f, wf);
    let (v, f) = flat(&ply::load(fixture("sphere_ascii.ply")).unwrap());
    assert!(
        v.iter().zip(&wv).all(|(a, b)| (a - b).abs() < 1e-7),
        "ascii vertices"
    );
    assert_eq!(f, wf);
    let (wv, wf) = expected("quads");
    let (v, f) = flat(&ply::load(fixture("quads_big_endian.ply")).unwrap());
    assert_eq!(v, wv);
    assert_eq!(f, wf, "quads become triangle fans in the file's winding");
}

#[test]
fn bad_ply_files_are_errors_naming_the_file_and_place() {
    let good = std::fs::read(fixture("sphere_binary.ply")).unwrap();
    let head_end = good.windows(10).position(|w| w == b"end_header").unwrap() + 11;
    // Every truncation of the body is an error naming the element (never a panic).
    for n in head_end..good.len() {
        let e = ply::parse("cut.ply", &good[..n]).unwrap_err().to_string();
        assert!(
            e.contains("cut.ply") && e.contains("ends early"),
            "{n}: {e}"
        );
    }
    let text = String::from_utf8_lossy(&good[..head_end]).to_string();
    let with = |from: &str, to: &str| {
        let mut b = text.replace(from, to).into_bytes();
        b.extend_from_slice(&good[head_end..]);
        ply::parse("bad.ply", &b).unwrap_err().to_string()
    };
    assert!(with("element vertex 42", "element vertex 99999999999").contains("more elements than"));
    assert!(with("property float x\n", "").contains("lacks one of x, y, z"));
    assert!(with("binary_little_endian", "binary_middle_endian").contains("unknown format"));
    assert!(with("vertex_indices", "corners").contains("no `vertex_indices`"));
    // A face index past the vertices, and a coordinate of 3.4e38.
    let mut b = good.clone();
    let first_face = head_end + 42 * 16;
    b[first_face + 1..first_face + 5].copy_from_slice(&500i32.to_le_bytes());
    let e = ply::parse("idx.ply", &b).unwrap_err().to_string();
    assert!(e.contains("face 0 refers to vertex 500"), "{e}");
    let mut b = good.clone();
    b[head_end..head_end + 4].copy_from_slice(&3.4e38f32.to_le_bytes());
    let e = ply::parse("far.ply", &b).unwrap_err().to_string();
    assert!(e.contains("vertex 0"), "{e}");
    assert!(ply::parse("text.ply", b"hello")
        .unwrap_err()
        .to_string()
        .contains("end_header"));
}
