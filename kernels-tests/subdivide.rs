use crate::common::*;
use hopgpu::kernels::subdivide::{self, cpu};

#[test]
fn midpoints_match_twin_batched() {
    let mut rng = Rng::new(120);
    for &(batch, nv, nf) in &[(1usize, 3usize, 1usize), (7, 33, 40), (2, 257, 500)] {
        let faces: Vec<[u32; 3]> = (0..nf)
            .map(|_| {
                let a = (rng.next_u64() % nv as u64) as u32;
                let b = (a + 1 + (rng.next_u64() % (nv as u64 - 1)) as u32) % nv as u32;
                let mut c = (rng.next_u64() % nv as u64) as u32;
                while c == a || c == b {
                    c = (c + 1) % nv as u32;
                }
                [a, b, c]
            })
            .collect();
        let (_, edges) = cpu::subdivide(nv, &faces);
        let base = rng.vec(batch * nv * 3, 1.0);
        let tb = upload("base", &[batch, nv, 3], &base);
        let te = upload("edges", &[edges.len(), 2], &subdivide::edge_words(&edges));
        let out = poisoned("dense", &[batch, nv + edges.len(), 3]);
        let got = run_one(&out, |p, o| {
            let (b, e) = (p.external(&tb), p.external(&te));
            subdivide::midpoints(p, batch, nv, e, b, o)
        });
        let want: Vec<f32> = (0..batch)
            .flat_map(|b| cpu::midpoints(&base[b * nv * 3..(b + 1) * nv * 3], &edges))
            .collect();
        assert_close(
            &format!("midpoints b{batch} v{nv} f{nf}"),
            &got,
            &want,
            1e-7,
        );
    }
}

#[test]
fn subdividing_a_tetrahedron_gives_one_midpoint_per_edge_and_four_faces_each() {
    let faces = [[0u32, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
    let (f, e) = cpu::subdivide(4, &faces);
    assert_eq!(e.len(), 6);
    assert_eq!(f.len(), 16);
    // Every edge is sorted and unique; ordered by (hi, lo).
    assert_eq!(e, vec![[0, 1], [0, 2], [1, 2], [0, 3], [1, 3], [2, 3]]);
    // The subdivided surface is still closed: each undirected edge in exactly two faces.
    let mut count = std::collections::HashMap::new();
    for t in &f {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    assert!(count.values().all(|&c| c == 2));
}
