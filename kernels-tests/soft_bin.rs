//! soft_bin: the screen-tile face lists against the binning twin.

use crate::common::*;
use hopgpu::kernels::soft_bin::{self, cpu};
use hopgpu::kernels::{sdf, soft};

/// A random soup of small triangles over and around the image, 0.4–0.8 m away.
fn soup(n: usize, seed: u64) -> (Vec<f32>, Vec<[u32; 3]>) {
    let mut rng = Rng::new(seed);
    let mut v = Vec::new();
    for _ in 0..n {
        let (x, y, z) = (
            rng.uniform() * 0.5,
            rng.uniform() * 0.4,
            0.6 + 0.2 * rng.uniform(),
        );
        for _ in 0..3 {
            v.extend([x + 0.03 * rng.uniform(), y + 0.03 * rng.uniform(), z]);
        }
    }
    let f = (0..n as u32)
        .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
        .collect();
    (v, f)
}

/// The GPU's tile lists of one mesh as they are stored (`None` for a tile searched over all
/// faces); soft_bin_sort leaves them in ascending face order.
fn gpu_lists(s: &soft::SoftParams, v: &[f32], f: &[[u32; 3]]) -> Vec<Option<Vec<u32>>> {
    let g = gpu();
    let nv = v.len() / 3;
    let (tv, tf) = (
        upload("v", &[nv, 3], v),
        upload("f", &[f.len(), 3], &sdf::face_words(f, nv).unwrap()),
    );
    let mut plan = hopgpu::PlanBuilder::new(g);
    let (a, b) = (plan.external(&tv), plan.external(&tf));
    let bins = soft_bin::bin_faces(&mut plan, s, 1, a, b).unwrap();
    for x in [bins.counts, bins.offsets, bins.lists] {
        plan.keep(x);
    }
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    let read = |x| -> Vec<u32> {
        g.download(plan.output(x).unwrap())
            .unwrap()
            .iter()
            .map(|w| w.to_bits())
            .collect()
    };
    let (counts, offsets, lists) = (read(bins.counts), read(bins.offsets), read(bins.lists));
    let nt = bins.tiles[0] * bins.tiles[1];
    assert_eq!(counts[nt], 0, "spill counter starts at 0");
    (0..nt)
        .map(|t| {
            (offsets[t] != u32::MAX).then(|| {
                let o = offsets[t] as usize;
                lists[o..o + counts[t] as usize].to_vec()
            })
        })
        .collect()
}

#[test]
fn tile_lists_hold_every_face_whose_box_touches_the_tile() {
    let (v, f) = soup(300, 300);
    for &(w, h) in &[(1usize, 1usize), (7, 5), (33, 17), (100, 61)] {
        let s = hopgpu::render::soft::SoftSettings {
            width: w,
            height: h,
            fx: 1.1 * w as f32,
            fy: 1.1 * w as f32,
            cx: w as f32 / 2.0,
            cy: h as f32 / 2.0,
            sigma_ndc2: 1e-4,
            blur_radius_ndc: 9.21e-4,
            faces_per_pixel: 10,
            ndc_side: None,
        }
        .kernel_params();
        let got = gpu_lists(&s, &v, &f);
        let (inner, outer) = (
            cpu::tile_faces(&s, &v, &f, -0.01),
            cpu::tile_faces(&s, &v, &f, 0.01),
        );
        for (t, l) in got.iter().enumerate() {
            let l = l.as_ref().expect("the default capacity holds every list");
            assert!(l.windows(2).all(|p| p[0] < p[1]), "tile {t}: duplicates");
            assert!(
                inner[t].iter().all(|x| l.binary_search(x).is_ok()),
                "{w}x{h} tile {t} misses faces"
            );
            assert!(
                l.iter().all(|x| outer[t].binary_search(x).is_ok()),
                "{w}x{h} tile {t} has faces whose box is away from it"
            );
        }
    }
}

#[test]
fn tiles_from_the_first_that_does_not_fit_are_marked() {
    let (v, f) = soup(300, 301);
    let mut s = hopgpu::render::soft::SoftSettings {
        width: 64,
        height: 40,
        fx: 70.0,
        fy: 70.0,
        cx: 32.0,
        cy: 20.0,
        sigma_ndc2: 1e-4,
        blur_radius_ndc: 9.21e-4,
        faces_per_pixel: 10,
        ndc_side: None,
    }
    .kernel_params();
    let full = gpu_lists(&s, &v, &f);
    let sizes: Vec<usize> = full.iter().map(|l| l.as_ref().unwrap().len()).collect();
    let cap = sizes.iter().sum::<usize>() / 2;
    s.bin_capacity = Some(cap);
    let got = gpu_lists(&s, &v, &f);
    let mut end = 0;
    for (t, l) in got.iter().enumerate() {
        end += sizes[t];
        match l {
            Some(l) => {
                assert!(end <= cap, "tile {t} ends at {end}, past capacity {cap}");
                assert_eq!(l, full[t].as_ref().unwrap(), "tile {t}");
            }
            None => assert!(end > cap, "tile {t} ends at {end} yet is marked"),
        }
    }
    assert!(got.iter().any(Option::is_none) && got.iter().any(Option::is_some));
}

#[test]
fn long_tile_lists_filled_concurrently_come_out_in_face_order() {
    // 1500 small triangles over one 8 × 8 tile (over a thousand cover a pixel centre there)
    // and a few elsewhere: the fill's atomics race
    // hardest there, and soft_bin_sort must still leave the twin's list in face order (or,
    // past its step budget, mark the tile to be searched over all faces).
    let mut rng = Rng::new(77);
    let mut v = Vec::new();
    let n = 420;
    for i in 0..n {
        let (x, y) = if i < 400 {
            (-0.02, -0.02)
        } else {
            (0.1 + 0.01 * (i - 400) as f32, 0.08)
        };
        for _ in 0..3 {
            v.extend([x + 0.004 * rng.uniform(), y + 0.004 * rng.uniform(), 0.5]);
        }
    }
    let f: Vec<[u32; 3]> = (0..n as u32)
        .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
        .collect();
    let s = hopgpu::render::soft::SoftSettings {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx: 32.0,
        cy: 24.0,
        sigma_ndc2: 1e-6,
        blur_radius_ndc: 1e-5,
        faces_per_pixel: 10,
        ndc_side: None,
    }
    .kernel_params();
    let want = cpu::tile_faces(&s, &v, &f, 0.0);
    let longest = want.iter().map(Vec::len).max().unwrap_or(0);
    assert!(
        (200..=345).contains(&longest),
        "the test needs a crowded tile within the budget (longest list {longest})"
    );
    for run in 0..3 {
        let got = gpu_lists(&s, &v, &f);
        for (t, (g, w)) in got.iter().zip(&want).enumerate() {
            if let Some(g) = g {
                assert_eq!(
                    g, w,
                    "run {run}, tile {t}: not the twin's list in face order"
                );
            }
        }
        let crowded = want.iter().position(|l| l.len() == longest).unwrap();
        assert!(
            got[crowded].is_some(),
            "the crowded tile's sort ran out of budget"
        );
    }
}
