use crate::common::*;
use hopgpu::kernels::layout::{self, cpu, Block, CopyDesc};

#[test]
fn copy2d_places_a_block_and_leaves_the_rest() {
    let mut rng = Rng::new(70);
    for &(batch, rows, cols) in &[
        (1usize, 1usize, 1usize),
        (2, 7, 33),
        (3, 257, 5),
        (1, 33, 130),
    ] {
        let src = rng.vec(batch * rows * (cols + 3) + 2, 1.0);
        let from = Block {
            off: 2,
            batch_stride: rows * (cols + 3),
            row_stride: cols + 3,
        };
        let to = Block {
            off: 1,
            batch_stride: (rows + 1) * (cols + 1),
            row_stride: cols + 1,
        };
        let n_out = batch * (rows + 1) * (cols + 1) + 1;
        let ts = upload("src", &[src.len()], &src);
        let out = poisoned("out", &[n_out]);
        let got = run_one(&out, |p, o| {
            let sv = p.external(&ts);
            layout::copy2d(
                p,
                &CopyDesc {
                    batch,
                    rows,
                    cols,
                    from,
                    to,
                },
                sv,
                o,
            )
        });
        let mut want = vec![f32::NAN; n_out];
        cpu::copy2d(
            &CopyDesc {
                batch,
                rows,
                cols,
                from,
                to,
            },
            &src,
            &mut want,
        );
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(
                g.to_bits() == w.to_bits() || (g.is_nan() && w.is_nan()),
                "copy2d {batch}x{rows}x{cols} at {i}: {g} vs {w}"
            );
        }
    }
}

#[test]
fn transpose_matches_twin() {
    let mut rng = Rng::new(71);
    for &(batch, rows, cols) in &[
        (1usize, 1usize, 1usize),
        (2, 7, 33),
        (1, 257, 17),
        (3, 16, 16),
    ] {
        let src = rng.vec(batch * rows * cols, 1.0);
        let ts = upload("src", &[batch, rows, cols], &src);
        let out = poisoned("out", &[batch, cols, rows]);
        let got = run_one(&out, |p, o| {
            let sv = p.external(&ts);
            layout::transpose(p, batch, rows, cols, sv, o)
        });
        assert_close(
            "transpose",
            &got,
            &cpu::transpose(batch, rows, cols, &src),
            0.0,
        );
    }
}
