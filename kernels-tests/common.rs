//! Shared test helpers: one device per test binary, a seeded generator, error measures.

use std::sync::OnceLock;

use hopgpu::gpu::{Gpu, PlanBuilder, Tensor, Value};

/// The process-wide device (lavapipe in CI). Tests share it; its pipeline cache persists.
pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::new() {
        Ok(g) => g,
        Err(e) => panic!("tests need a GPU adapter (lavapipe is fine): {e}"),
    })
}

/// The golden-case directory: `HOPGPU_GOLDEN_DIR` when set, else the cases committed in
/// `kernels-tests/golden/` (see its README).
pub fn golden_dir() -> std::path::PathBuf {
    match std::env::var("HOPGPU_GOLDEN_DIR") {
        Ok(d) if !d.is_empty() => std::path::PathBuf::from(d),
        _ => std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("kernels-tests/golden"),
    }
}

/// xorshift64* — deterministic, dependency-free.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    pub fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform() * scale).collect()
    }
}

/// ‖a − b‖ / ‖b‖ in f64; any NaN or length mismatch gives +∞ so it can never pass.
pub fn rel_err(got: &[f32], want: &[f32]) -> f64 {
    if got.len() != want.len() || got.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    let num: f64 = got
        .iter()
        .zip(want)
        .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
        .sum();
    let den: f64 = want.iter().map(|b| (*b as f64).powi(2)).sum();
    if den == 0.0 {
        return num.sqrt();
    }
    (num / den).sqrt()
}

#[track_caller]
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f64) {
    let e = rel_err(got, want);
    assert!(
        e <= tol,
        "{what}: relative error {e:.3e} > {tol:.1e} (len {} vs {})",
        got.len(),
        want.len()
    );
}

/// An output tensor filled with NaN, so that any element the kernel fails to write shows.
pub fn poisoned(name: &str, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    gpu()
        .upload(name, shape, &vec![f32::NAN; n])
        .expect("upload poisoned output")
}

pub fn upload(name: &str, shape: &[usize], data: &[f32]) -> Tensor {
    gpu().upload(name, shape, data).expect("upload")
}

/// Builds a plan with `record`, runs it once, and downloads `out`.
pub fn run_one(
    out: &Tensor,
    record: impl FnOnce(&mut PlanBuilder, Value) -> hopgpu::Result<()>,
) -> Vec<f32> {
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let o = plan.external(out);
    record(&mut plan, o).expect("record");
    let plan = plan.build().expect("build");
    plan.run(g).expect("run");
    g.download(out).expect("download")
}

/// The awkward sizes every kernel is tested at.
pub const AWKWARD: &[usize] = &[1, 7, 33, 257];

/// Sparse skinning weights [verts × 16] like MANO's: joint `v % 16` and each other joint with
/// probability about (1 − threshold) / 2, rows summing to one.
pub fn sparse_weights(rng: &mut Rng, verts: usize, threshold: f32) -> Vec<f32> {
    let mut w = vec![0.0f32; verts * 16];
    for (v, row) in w.chunks_exact_mut(16).enumerate() {
        let raw: Vec<f32> = (0..16)
            .map(|j| {
                if j == v % 16 || rng.uniform() > threshold {
                    rng.uniform().abs() + 0.01
                } else {
                    0.0
                }
            })
            .collect();
        let s: f32 = raw.iter().sum();
        for (o, r) in row.iter_mut().zip(&raw) {
            *o = r / s;
        }
    }
    w
}
