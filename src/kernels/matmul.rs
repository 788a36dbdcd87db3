//! Batched, strided matrix products `C = A · op(B) (+ bias)` with B either `[N, K]` (torch's
//! Linear weight layout, and `Q · Kᵀ`) or `[K, N]`; B may be stored f32, f16 or bf16.
//! `kernels::linear` is the `x · Wᵀ + b` layer, with variants per adapter.

use super::{check_extent, check_f32, check_u32, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/matmul.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/matmul.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "matmul",
    source: SOURCE,
    entry: "matmul",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
        Access::Read,
    ],
};

/// Output tile of one workgroup (8×8 threads × 4×4 each).
const TILE: usize = 32;

/// Where one operand's elements are: `off + z_outer·batch_outer + z_inner·batch_inner +
/// row·row_stride + col` (all in elements).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Strides {
    /// Element offset of element (0, 0) of the first matrix.
    pub off: usize,
    /// Elements between consecutive rows.
    pub row_stride: usize,
    /// Elements between consecutive matrices of the outer batch index.
    pub batch_outer: usize,
    /// Elements between consecutive matrices of the inner batch index.
    pub batch_inner: usize,
}

impl Strides {
    /// A contiguous stack of `[rows, cols]` matrices.
    pub fn contiguous(rows: usize, cols: usize) -> Strides {
        Strides {
            off: 0,
            row_stride: cols,
            batch_outer: rows * cols,
            batch_inner: 0,
        }
    }
    fn last_index(&self, outer: usize, inner: usize, rows: usize, cols: usize) -> usize {
        self.off
            + (outer - 1) * self.batch_outer
            + (inner - 1) * self.batch_inner
            + (rows - 1) * self.row_stride
            + cols
            - 1
    }
}

/// Layout of the B operand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BLayout {
    /// B(n, k) at row n, column k: torch Linear weights `[out, in]`, keys for `Q · Kᵀ`.
    NK,
    /// B(k, n) at row k, column n: values for `P · V`.
    KN,
}

/// A batched product: `batch_outer · batch_inner` products of `[m, k] · op(B) → [m, n]`.
#[derive(Clone, Copy, Debug)]
pub struct MatmulDesc {
    /// Rows of A and C.
    pub m: usize,
    /// Columns of C (rows of B for [`BLayout::NK`], columns for [`BLayout::KN`]).
    pub n: usize,
    /// The contracted dimension: columns of A.
    pub k: usize,
    /// Number of outer batch indices (e.g. the batch).
    pub batch_outer: usize,
    /// Number of inner batch indices (e.g. attention heads).
    pub batch_inner: usize,
    /// Whether B is stored `[N, K]` or `[K, N]`.
    pub b_layout: BLayout,
    /// Strides of A (`[m, k]` matrices).
    pub a: Strides,
    /// Strides of B (`[n, k]` or `[k, n]` matrices, per `b_layout`).
    pub b: Strides,
    /// Strides of C (`[m, n]` matrices).
    pub c: Strides,
    /// Element offset of the bias in its tensor (when a bias is given).
    pub bias_off: usize,
}

/// Records `C = A · op(B) + bias` as described by `desc`. A, bias and C are f32; B may be
/// f32, f16 or bf16. Every index the product touches is checked against the tensors.
pub fn matmul(
    plan: &mut PlanBuilder,
    desc: &MatmulDesc,
    a: Value,
    b: Value,
    bias: Option<Value>,
    c: Value,
) -> Result<()> {
    let d = desc;
    if d.m == 0 || d.n == 0 || d.batch_outer == 0 || d.batch_inner == 0 {
        return Ok(());
    }
    check_f32(plan, a, "matmul A")?;
    check_f32(plan, c, "matmul output")?;
    let (o, i) = (d.batch_outer, d.batch_inner);
    if d.k > 0 {
        check_extent(plan, a, "matmul A", d.a.last_index(o, i, d.m, d.k))?;
        let (br, bc) = match d.b_layout {
            BLayout::NK => (d.n, d.k),
            BLayout::KN => (d.k, d.n),
        };
        check_extent(plan, b, "matmul B", d.b.last_index(o, i, br, bc))?;
    }
    check_extent(plan, c, "matmul output", d.c.last_index(o, i, d.m, d.n))?;
    if let Some(bv) = bias {
        check_f32(plan, bv, "bias")?;
        check_extent(plan, bv, "bias", d.bias_off + d.n - 1)?;
    }
    let batches = o * i;
    if batches > plan.gpu().limits().max_compute_workgroups_per_dimension as usize {
        return Err(Error::Invalid(format!(
            "matmul batch of {batches} exceeds the adapter's workgroup limit"
        )));
    }
    let flags = bias.is_some() as u32 | if d.b_layout == BLayout::KN { 2 } else { 0 };
    let u = |what: &str, v: usize| check_u32(what, v);
    let p = words(&[
        u("m", d.m)?,
        u("n", d.n)?,
        u("k", d.k)?,
        flags,
        u("a offset", d.a.off)?,
        u("a row stride", d.a.row_stride)?,
        u("a batch stride", d.a.batch_outer)?,
        u("a inner stride", d.a.batch_inner)?,
        u("b offset", d.b.off)?,
        u("b row stride", d.b.row_stride)?,
        u("b batch stride", d.b.batch_outer)?,
        u("b inner stride", d.b.batch_inner)?,
        u("c offset", d.c.off)?,
        u("c row stride", d.c.row_stride)?,
        u("c batch stride", d.c.batch_outer)?,
        u("c inner stride", d.c.batch_inner)?,
        u("inner batch", i)?,
        u("bias offset", d.bias_off)?,
        0,
        0,
    ]);
    let dtype = plan.dtype(b).shader_code() as f64;
    let bias_v = bias.unwrap_or(a);
    let wg = [
        u("n tiles", d.n.div_ceil(TILE))?,
        u("m tiles", d.m.div_ceil(TILE))?,
        batches as u32,
    ];
    plan.dispatch(&SPEC, &[("W_DTYPE", dtype)], &p, &[c, a, b, bias_v], wg)
}

/// CPU twins (f64 accumulation). B is given as f32 values (decode halves first).
pub mod cpu {
    use super::{BLayout, MatmulDesc};

    /// Writes every element of C that `desc` addresses; other elements of `c` are untouched.
    pub fn matmul(desc: &MatmulDesc, a: &[f32], b: &[f32], bias: Option<&[f32]>, c: &mut [f32]) {
        let d = desc;
        for zo in 0..d.batch_outer {
            for zi in 0..d.batch_inner {
                let ab = d.a.off + zo * d.a.batch_outer + zi * d.a.batch_inner;
                let bb = d.b.off + zo * d.b.batch_outer + zi * d.b.batch_inner;
                let cb = d.c.off + zo * d.c.batch_outer + zi * d.c.batch_inner;
                for m in 0..d.m {
                    for n in 0..d.n {
                        let mut acc = bias.map_or(0.0, |bv| bv[d.bias_off + n] as f64);
                        for k in 0..d.k {
                            let bi = match d.b_layout {
                                BLayout::NK => bb + n * d.b.row_stride + k,
                                BLayout::KN => bb + k * d.b.row_stride + n,
                            };
                            acc += a[ab + m * d.a.row_stride + k] as f64 * b[bi] as f64;
                        }
                        c[cb + m * d.c.row_stride + n] = acc as f32;
                    }
                }
            }
        }
    }
}
