//! EC-fit's contact terms: a sparse linear map over 3-vectors (contact points from mesh vertices
//! and, transposed, their gradients back onto the vertices) and the contact loss with its
//! gradients, in one of two forms ([`ContactForm`]): hopgpu's L_con = mean_c ‖h_c − o_c‖
//! (metres, the default) or published EC-fit's `mse_loss(h, o)` = (1/3C) Σ_c ‖h_c − o_c‖² (m²).

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, Gpu, KernelSpec, PlanBuilder, Tensor, Value};

/// `shaders/contact.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/contact.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U};
const GATHER: KernelSpec = KernelSpec {
    family: "contact",
    source: SOURCE,
    entry: "sparse_gather",
    bindings: &[U, W, R, R, R, R],
};
const LOSS: KernelSpec = KernelSpec {
    family: "contact",
    source: SOURCE,
    entry: "contact_loss",
    bindings: &[U, W, W, W, R, R],
};
const LOSS_SQUARED: KernelSpec = KernelSpec {
    family: "contact",
    source: SOURCE,
    entry: "contact_loss_squared",
    bindings: &[U, W, W, W, R, R],
};

/// Which definition of the contact loss [`contact_loss`] computes over C contact pairs
/// (h_c, o_c) of one hypothesis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ContactForm {
    /// L_con = (1/C) Σ_c ‖h_c − o_c‖, in metres (hopgpu's form, the default; see
    /// `cpu::contact_loss`). Its subgradient at h_c = o_c is 0.
    #[default]
    MeanDistance,
    /// L_con = `torch.nn.functional.mse_loss(h, o)` = the mean over all C × 3 components of
    /// (h − o)² = (1/3C) Σ_c ‖h_c − o_c‖², in square metres: published EC-fit's contact loss
    /// (github ZJHTerry18/ec-fit, `calculate_contact_loss`); see `cpu::contact_loss_mean_squared`.
    MeanSquared,
}

/// A sparse [rows × cols] matrix in CSR form, applied to 3-vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct Csr {
    /// Number of rows (outputs).
    pub rows: usize,
    /// Number of columns (inputs).
    pub cols: usize,
    /// rows + 1 offsets into `index` / `weight`.
    pub start: Vec<u32>,
    /// Column of each stored entry.
    pub index: Vec<u32>,
    /// Weight of each stored entry.
    pub weight: Vec<f32>,
}

impl Csr {
    /// From per-row (column, weight) lists; a column ≥ `cols` is an error naming the row.
    pub fn from_rows(rows: &[Vec<(u32, f32)>], cols: usize) -> Result<Csr> {
        let mut c = Csr {
            rows: rows.len(),
            cols,
            start: vec![0],
            index: Vec::new(),
            weight: Vec::new(),
        };
        for (r, row) in rows.iter().enumerate() {
            for &(j, w) in row {
                if j as usize >= cols {
                    return Err(Error::Invalid(format!(
                        "sparse map row {r}: column {j} is past the {cols} columns"
                    )));
                }
                if !w.is_finite() {
                    return Err(Error::Invalid(format!(
                        "sparse map row {r}: weight {w} is not finite"
                    )));
                }
                c.index.push(j);
                c.weight.push(w);
            }
            c.start
                .push(check_u32("sparse map entries", c.index.len())?);
        }
        Ok(c)
    }

    /// The transpose ([cols × rows]), e.g. to carry contact gradients back onto vertices.
    pub fn transpose(&self) -> Csr {
        let mut rows = vec![Vec::new(); self.cols];
        for r in 0..self.rows {
            for e in self.start[r] as usize..self.start[r + 1] as usize {
                rows[self.index[e] as usize].push((r as u32, self.weight[e]));
            }
        }
        let mut t = Csr {
            rows: self.cols,
            cols: self.rows,
            start: vec![0],
            index: Vec::new(),
            weight: Vec::new(),
        };
        for row in rows {
            for (j, w) in row {
                t.index.push(j);
                t.weight.push(w);
            }
            t.start.push(t.index.len() as u32);
        }
        t
    }

    /// Uploads the three arrays (an empty matrix gets one padding entry: bindings cannot be
    /// empty).
    pub fn upload(&self, gpu: &Gpu, name: &str) -> Result<CsrTensors> {
        let bits = |v: &[u32]| -> Vec<f32> {
            let mut w: Vec<f32> = v.iter().map(|&x| f32::from_bits(x)).collect();
            if w.is_empty() {
                w.push(0.0);
            }
            w
        };
        let mut weight = self.weight.clone();
        if weight.is_empty() {
            weight.push(0.0);
        }
        Ok(CsrTensors {
            rows: self.rows,
            cols: self.cols,
            start: gpu.upload(
                &format!("{name}.start"),
                &[self.start.len()],
                &bits(&self.start),
            )?,
            index: gpu.upload(
                &format!("{name}.index"),
                &[weight.len()],
                &bits(&self.index),
            )?,
            weight: gpu.upload(&format!("{name}.weight"), &[weight.len()], &weight)?,
        })
    }
}

/// A [`Csr`] on the device.
#[derive(Clone, Debug)]
pub struct CsrTensors {
    /// Number of rows (outputs).
    pub rows: usize,
    /// Number of columns (inputs).
    pub cols: usize,
    /// [`Csr::start`] as u32 bits in an f32 tensor.
    pub start: Tensor,
    /// [`Csr::index`] as u32 bits in an f32 tensor (one padding entry when empty).
    pub index: Tensor,
    /// [`Csr::weight`] (one padding entry when empty).
    pub weight: Tensor,
}

/// `x` [B, cols, 3] → `out` [B, rows, 3] = M · x per hypothesis.
pub fn sparse_gather(
    plan: &mut PlanBuilder,
    batch: usize,
    m: &CsrTensors,
    x: Value,
    out: Value,
) -> Result<()> {
    check_f32(plan, x, "sparse map input")?;
    check_numel(plan, x, "sparse map input", batch * m.cols * 3)?;
    check_numel(plan, out, "sparse map output", batch * m.rows * 3)?;
    if m.rows == 0 || batch == 0 {
        return Err(Error::Invalid(format!(
            "sparse map: {} rows, batch {batch}",
            m.rows
        )));
    }
    let (s, i, w) = (
        plan.external(&m.start),
        plan.external(&m.index),
        plan.external(&m.weight),
    );
    let p = words(&[
        check_u32("rows", m.rows)?,
        check_u32("columns", m.cols)?,
        check_u32("batch", batch)?,
        0,
    ]);
    let mut g = grid(plan, m.rows, 64)?;
    g[2] = check_u32("batch", batch)?;
    plan.dispatch(&GATHER, &[], &p, &[out, s, i, w, x], g)
}

/// `hand` [B or 1, C, 3] and `object` [B, C, 3] contact points (metres) → per hypothesis b
/// the unweighted L_con (as defined by `form`) at `losses`[b · stride + slot] (`at` =
/// (stride, slot)), and `grad_object`, `grad_hand` [B, C, 3] = ∂(weight · L_con)/∂o, ∂/∂h.
#[allow(clippy::too_many_arguments)]
pub fn contact_loss(
    plan: &mut PlanBuilder,
    batch: usize,
    weight: f32,
    form: ContactForm,
    hand: Value,
    object: Value,
    grad_object: Value,
    grad_hand: Value,
    losses: Value,
    at: (usize, usize),
) -> Result<()> {
    check_f32(plan, object, "object contact points")?;
    let c = numel(plan, object) / 3 / batch.max(1);
    if c == 0 || batch == 0 || numel(plan, object) != batch * c * 3 {
        return Err(Error::shape(
            format!("object contact points `{}`", plan.name(object)),
            format!("[{batch}, C ≥ 1, 3]"),
            format!("{:?}", plan.shape(object)),
        ));
    }
    let per_batch = match numel(plan, hand) {
        n if n == c * 3 => 0,
        n if n == batch * c * 3 => 1,
        _ => {
            return Err(Error::shape(
                format!("hand contact points `{}`", plan.name(hand)),
                format!("[{batch} or 1, {c}, 3]"),
                format!("{:?}", plan.shape(hand)),
            ))
        }
    };
    check_numel(plan, grad_object, "∂L/∂object points", batch * c * 3)?;
    check_numel(plan, grad_hand, "∂L/∂hand points", batch * c * 3)?;
    let (stride, slot) = at;
    if slot >= stride {
        return Err(Error::Invalid(format!(
            "contact loss: slot {slot} is outside a loss row of {stride}"
        )));
    }
    check_numel(plan, losses, "losses", batch * stride)?;
    let p = words(&[
        check_u32("contacts", c)?,
        per_batch,
        check_u32("loss stride", stride)?,
        check_u32("loss slot", slot)?,
        weight.to_bits(),
        0,
        0,
        0,
    ]);
    let spec = match form {
        ContactForm::MeanDistance => &LOSS,
        ContactForm::MeanSquared => &LOSS_SQUARED,
    };
    plan.dispatch(
        spec,
        &[],
        &p,
        &[grad_object, grad_hand, losses, hand, object],
        [check_u32("batch", batch)?, 1, 1],
    )
}

/// CPU twins (f64).
pub mod cpu {
    use super::Csr;

    /// `x` [cols × 3] → [rows × 3].
    pub fn sparse_gather(m: &Csr, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; m.rows * 3];
        for r in 0..m.rows {
            for e in m.start[r] as usize..m.start[r + 1] as usize {
                let j = m.index[e] as usize;
                for k in 0..3 {
                    out[r * 3 + k] += m.weight[e] as f64 * x[j * 3 + k];
                }
            }
        }
        out
    }

    /// (L_con, ∂L_con/∂o) for one hypothesis; ∂/∂h is the negative.
    pub fn contact_loss(hand: &[f64], object: &[f64]) -> (f64, Vec<f64>) {
        let c = object.len() / 3;
        let mut loss = 0.0;
        let mut grad = vec![0.0; c * 3];
        for i in 0..c {
            let d = [
                object[i * 3] - hand[i * 3],
                object[i * 3 + 1] - hand[i * 3 + 1],
                object[i * 3 + 2] - hand[i * 3 + 2],
            ];
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            loss += n / c as f64;
            if n > 0.0 {
                for k in 0..3 {
                    grad[i * 3 + k] = d[k] / n / c as f64;
                }
            }
        }
        (loss, grad)
    }

    /// EC-fit's form ([`ContactForm::MeanSquared`](super::ContactForm::MeanSquared)) for one
    /// hypothesis: (L_con = (1/3C) Σ_c ‖o_c − h_c‖², ∂L_con/∂o = 2 (o − h) / 3C); ∂/∂h is the
    /// negative.
    pub fn contact_loss_mean_squared(hand: &[f64], object: &[f64]) -> (f64, Vec<f64>) {
        let m = object.len() as f64;
        let d: Vec<f64> = object.iter().zip(hand).map(|(o, h)| o - h).collect();
        let loss = d.iter().map(|x| x * x).sum::<f64>() / m;
        (loss, d.iter().map(|x| 2.0 * x / m).collect())
    }
}
