//! Data movement: strided 2-D block copies (slice, concatenate, prepend tokens, split packed
//! projections) and batched transposes.

use super::{check_extent, check_f32, check_numel, check_u32, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/layout.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/layout.wgsl");

const B: &[Access] = &[Access::Uniform, Access::ReadWrite, Access::Read];
const COPY: KernelSpec = KernelSpec {
    family: "layout",
    source: SOURCE,
    entry: "copy2d",
    bindings: B,
};
const TRANSPOSE: KernelSpec = KernelSpec {
    family: "layout",
    source: SOURCE,
    entry: "transpose",
    bindings: B,
};

/// A strided block: element `(z, r, c)` at `off + z·batch_stride + r·row_stride + c`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Block {
    /// Element offset of element (0, 0, 0).
    pub off: usize,
    /// Elements between consecutive `z`.
    pub batch_stride: usize,
    /// Elements between consecutive rows.
    pub row_stride: usize,
}

/// A `batch × rows × cols` block copy between two strided layouts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CopyDesc {
    /// Number of blocks (`z` extent).
    pub batch: usize,
    /// Rows per block.
    pub rows: usize,
    /// Contiguous elements per row.
    pub cols: usize,
    /// Layout in the source.
    pub from: Block,
    /// Layout in the destination.
    pub to: Block,
}

impl CopyDesc {
    /// A flat copy of `n` contiguous elements.
    pub fn flat(n: usize) -> CopyDesc {
        CopyDesc {
            batch: 1,
            rows: 1,
            cols: n,
            ..Default::default()
        }
    }
}

/// Copies the block `d` from `src` to `out` (elements outside it untouched).
pub fn copy2d(plan: &mut PlanBuilder, d: &CopyDesc, src: Value, out: Value) -> Result<()> {
    let CopyDesc {
        batch,
        rows,
        cols,
        from,
        to,
    } = *d;
    if batch == 0 || rows == 0 || cols == 0 {
        return Ok(());
    }
    check_f32(plan, src, "copy source")?;
    check_f32(plan, out, "copy destination")?;
    let last =
        |b: &Block| b.off + (batch - 1) * b.batch_stride + (rows - 1) * b.row_stride + cols - 1;
    check_extent(plan, src, "copy source", last(&from))?;
    check_extent(plan, out, "copy destination", last(&to))?;
    let lim = plan.gpu().limits().max_compute_workgroups_per_dimension as usize;
    if rows > lim || batch > lim {
        return Err(Error::Invalid(format!(
            "copy of {batch}×{rows} rows exceeds the adapter's {lim} workgroups per dimension"
        )));
    }
    let u = check_u32;
    let p = words(&[
        u("batch", batch)?,
        u("rows", rows)?,
        u("cols", cols)?,
        u("src offset", from.off)?,
        u("src batch stride", from.batch_stride)?,
        u("src row stride", from.row_stride)?,
        u("dst offset", to.off)?,
        u("dst batch stride", to.batch_stride)?,
        u("dst row stride", to.row_stride)?,
        0,
        0,
        0,
    ]);
    plan.dispatch(
        &COPY,
        &[],
        &p,
        &[out, src],
        [
            u("column groups", cols.div_ceil(64))?,
            rows as u32,
            batch as u32,
        ],
    )
}

/// `src` [batch, rows, cols] → `out` [batch, cols, rows].
pub fn transpose(
    plan: &mut PlanBuilder,
    batch: usize,
    rows: usize,
    cols: usize,
    src: Value,
    out: Value,
) -> Result<()> {
    check_f32(plan, src, "transpose input")?;
    check_numel(plan, src, "transpose input", batch * rows * cols)?;
    check_numel(plan, out, "transpose output", batch * rows * cols)?;
    let u = check_u32;
    let p = words(&[
        u("batch", batch)?,
        u("rows", rows)?,
        u("cols", cols)?,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    ]);
    plan.dispatch(
        &TRANSPOSE,
        &[],
        &p,
        &[out, src],
        [
            u("col tiles", cols.div_ceil(16))?,
            u("row tiles", rows.div_ceil(16))?,
            u("batch", batch)?,
        ],
    )
}

/// CPU twins.
pub mod cpu {
    use super::CopyDesc;

    /// Copies the block `d` from `src` into `out`.
    pub fn copy2d(d: &CopyDesc, src: &[f32], out: &mut [f32]) {
        let CopyDesc {
            batch,
            rows,
            cols,
            from,
            to,
        } = *d;
        for z in 0..batch {
            for r in 0..rows {
                for c in 0..cols {
                    out[to.off + z * to.batch_stride + r * to.row_stride + c] =
                        src[from.off + z * from.batch_stride + r * from.row_stride + c];
                }
            }
        }
    }

    /// [batch, rows, cols] → [batch, cols, rows].
    pub fn transpose(batch: usize, rows: usize, cols: usize, src: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for z in 0..batch {
            for r in 0..rows {
                for c in 0..cols {
                    out[z * rows * cols + c * rows + r] = src[z * rows * cols + r * cols + c];
                }
            }
        }
        out
    }
}
