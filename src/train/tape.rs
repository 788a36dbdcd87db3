//! A reverse-mode tape over plan values: the training forward is recorded through the
//! [`Tape`]'s ops, each of which records its forward dispatches now and remembers what its
//! backward needs; [`Tape::backward`] then records the backward dispatches in reverse order.
//!
//! * Trainable weights are [`Param`]s: a view of the flat parameter tensor and the view of the
//!   same segment of the flat gradient tensor ([`ParamViews`]). Every parameter is used by one
//!   op per forward, so its gradient is *written* (not accumulated): the flat gradient tensor
//!   holds exactly this forward's gradient after the backward, with no zeroing pass.
//! * Activations that feed several ops get their gradients summed into a new intermediate
//!   (`elementwise::add`; a dispatch never reads and writes one buffer).
//! * Values that do not depend on a parameter (inputs, cached backbone tokens) get no
//!   gradient, and no op computes one for them.

use std::collections::{HashMap, HashSet};

use super::params::ParamTable;
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::activation::{self, Activation};
use crate::kernels::activation_backward;
use crate::kernels::attention::{self, AttentionDesc};
use crate::kernels::attention_backward::{self, GradRows};
use crate::kernels::elementwise;
use crate::kernels::layernorm;
use crate::kernels::layernorm_backward;
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::linear;
use crate::kernels::linear_backward::{self, GradMode, LinearGrads};
use crate::kernels::matmul::{self, BLayout, MatmulDesc, Strides};

/// A trainable tensor in a plan: its value and its gradient, views of the same segment.
#[derive(Clone, Copy, Debug)]
pub struct Param {
    /// The weights (a view of the flat parameters).
    pub value: Value,
    /// ∂L/∂weights (a view of the flat gradients), written by the backward.
    pub grad: Value,
}

/// The flat parameter and gradient tensors of a run and their layout.
pub struct ParamViews<'a> {
    /// The layout.
    pub table: &'a ParamTable,
    /// Parameters \[P\].
    pub params: &'a Tensor,
    /// Gradients \[P\].
    pub grads: &'a Tensor,
}

impl ParamViews<'_> {
    /// The segment of `name` from row `first_row` as a [`Param`] of the segment's shape.
    pub fn param(&self, plan: &mut PlanBuilder, name: &str, first_row: usize) -> Result<Param> {
        let s = self.table.segment(name, first_row)?;
        let shape = s.seg_shape();
        Ok(Param {
            value: plan.view(self.params, name, s.offset, &shape)?,
            grad: plan.view(self.grads, &format!("∂L/∂{name}"), s.offset, &shape)?,
        })
    }

    /// The gradient view of the segment of `name` from row `first_row`, shaped `shape` (same
    /// element count), e.g. a convolution weight's [D, C, p, p] as the [D, C·p·p] matrix.
    pub fn grad_as(
        &self,
        plan: &mut PlanBuilder,
        name: &str,
        first_row: usize,
        shape: &[usize],
    ) -> Result<Value> {
        let s = self.table.segment(name, first_row)?;
        if shape.iter().product::<usize>() != s.numel() {
            return Err(Error::shape(
                format!("gradient of `{name}`"),
                format!("{} elements", s.numel()),
                format!("{shape:?}"),
            ));
        }
        plan.view(self.grads, &format!("∂L/∂{name}"), s.offset, shape)
    }

    /// The whole tensor `name` (one segment).
    pub fn whole(&self, plan: &mut PlanBuilder, name: &str) -> Result<Param> {
        self.param(plan, name, 0)
    }
}

/// The parameters under one checkpoint prefix (`head.`, `object_backbone.`, …) and the tape
/// ops whose weights are `{name}.weight` / `{name}.bias` there; ops are labelled
/// `{prefix}{name}`.
pub struct Scope<'v, 'a> {
    /// The flat tensors and their layout.
    pub views: &'v ParamViews<'a>,
    /// Prefix of every tensor name.
    pub prefix: &'v str,
}

impl Scope<'_, '_> {
    /// The segment of `{prefix}{name}` from row `first_row` ([`ParamViews::param`]).
    pub fn param(&self, plan: &mut PlanBuilder, name: &str, first_row: usize) -> Result<Param> {
        self.views
            .param(plan, &format!("{}{name}", self.prefix), first_row)
    }

    /// The whole tensor `{prefix}{name}`.
    pub fn whole(&self, plan: &mut PlanBuilder, name: &str) -> Result<Param> {
        self.param(plan, name, 0)
    }

    /// `x · Wᵀ + b` with `{name}.weight` and `{name}.bias`.
    pub fn linear(
        &self,
        plan: &mut PlanBuilder,
        tape: &mut Tape,
        x: Value,
        name: &str,
    ) -> Result<Value> {
        let w = self.whole(plan, &format!("{name}.weight"))?;
        let b = self.whole(plan, &format!("{name}.bias"))?;
        tape.linear(plan, x, w, Some(b), &format!("{}{name}", self.prefix))
    }

    /// LayerNorm with `{name}.weight` and `{name}.bias`.
    pub fn layernorm(
        &self,
        plan: &mut PlanBuilder,
        tape: &mut Tape,
        x: Value,
        name: &str,
        eps: f32,
    ) -> Result<Value> {
        let g = self.whole(plan, &format!("{name}.weight"))?;
        let b = self.whole(plan, &format!("{name}.bias"))?;
        tape.layernorm(plan, x, g, b, eps, &format!("{}{name}", self.prefix))
    }
}

#[derive(Debug)]
enum Op {
    Linear {
        x: Value,
        w: Param,
        b: Option<Param>,
        y: Value,
    },
    LayerNorm {
        x: Value,
        g: Param,
        b: Param,
        eps: f32,
        y: Value,
    },
    Act {
        act: Activation,
        x: Value,
        y: Value,
    },
    Add {
        a: Value,
        b: Value,
        y: Value,
    },
    Attention {
        desc: AttentionDesc,
        q: Value,
        k: Value,
        v: Value,
        y: Value,
    },
    Transpose {
        batch: usize,
        rows: usize,
        cols: usize,
        x: Value,
        y: Value,
    },
    /// `x` [B, N, W] cut along its token axis into parts that cover it exactly.
    SplitTokens {
        x: Value,
        width: usize,
        tokens: usize,
        parts: Vec<(usize, usize, Value)>,
    },
    /// Patch embedding of `image` (no gradient) with `w` [D, C, p, p] and `b` \[D\].
    PatchEmbed {
        image: Value,
        /// ∂L/∂W as the [D, C·p·p] matrix (a view of the same gradient segment).
        w_grad: Value,
        b: Param,
        patch: usize,
        padding: usize,
        y: Value,
    },
    /// `y = x + p`, `p` repeated over `x`'s leading elements (`p` has `period` elements).
    AddBroadcast {
        x: Value,
        p: Value,
        period: usize,
        y: Value,
    },
    /// Rows `first .. first + rows` of a parameter (rows of `row_len`) as a value.
    ParamRows {
        param: Param,
        first: usize,
        rows: usize,
        row_len: usize,
        y: Value,
    },
    /// `y` [B, R + N, D] = [`row` (R rows of D, the same for every batch item) | `x` [B, N, D]].
    PrependRow {
        row: Value,
        x: Value,
        y: Value,
    },
    /// `y = x + s ⊙ branch` (layer-scale `s` \[C\]).
    AddScaled {
        x: Value,
        branch: Value,
        s: Param,
        y: Value,
    },
    /// SwiGLU: `y = silu(gate) ⊙ up` of `h` = [gate | up].
    SwiGlu {
        h: Value,
        y: Value,
    },
    /// `y` = `x`'s elements in order under another shape.
    Reshape {
        x: Value,
        y: Value,
    },
    /// Tokens `first .. first + count` of `x` [B, T, W] (the rest get zero gradient).
    SliceTokens {
        x: Value,
        first: usize,
        y: Value,
    },
    /// `y` [B, 1, W] = mean over the T tokens of `x` [B, T, W] (`weights` = 1/T, \[T\]).
    MeanTokens {
        x: Value,
        weights: Value,
        y: Value,
    },
}

/// The tape; see the module docs.
#[derive(Debug, Default)]
pub struct Tape {
    ops: Vec<Op>,
    live: HashSet<Value>,
}

fn batch_dims(plan: &PlanBuilder, x: Value, what: &str) -> Result<(usize, usize, usize)> {
    match plan.shape(x) {
        [b, t, w] => Ok((*b, *t, *w)),
        s => Err(Error::shape(
            format!("{what} `{}`", plan.name(x)),
            "[B, T, W]",
            format!("{s:?}"),
        )),
    }
}

impl Tape {
    /// An empty tape.
    pub fn new() -> Tape {
        Tape::default()
    }

    /// Ops recorded so far.
    pub fn len(&self) -> usize {
        self.ops.len()
    }

    /// Whether nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }

    fn needs_grad(&self, v: Value) -> bool {
        self.live.contains(&v)
    }

    fn mark(&mut self, y: Value, inputs: &[Value], has_param: bool) {
        if has_param || inputs.iter().any(|v| self.live.contains(v)) {
            self.live.insert(y);
        }
    }

    /// torch Linear `x · Wᵀ + b` → a new intermediate [..., out].
    pub fn linear(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        w: Param,
        b: Option<Param>,
        name: &str,
    ) -> Result<Value> {
        let mut shape = plan.shape(x).to_vec();
        let out = plan.shape(w.value)[0];
        match shape.last_mut() {
            Some(l) => *l = out,
            None => return Err(Error::shape(name, "[..., in]", "a scalar")),
        }
        let y = plan.temp(name, &shape)?;
        linear::linear(plan, x, w.value, b.map(|b| b.value), y)
            .map_err(|e| Error::Invalid(format!("`{name}`: {e}")))?;
        self.mark(y, &[x], true);
        self.ops.push(Op::Linear { x, w, b, y });
        Ok(y)
    }

    /// LayerNorm over the last axis → a new intermediate.
    pub fn layernorm(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        g: Param,
        b: Param,
        eps: f32,
        name: &str,
    ) -> Result<Value> {
        let shape = plan.shape(x).to_vec();
        let y = plan.temp(name, &shape)?;
        layernorm::layernorm(plan, x, g.value, b.value, eps, y)?;
        self.mark(y, &[x], true);
        self.ops.push(Op::LayerNorm { x, g, b, eps, y });
        Ok(y)
    }

    /// An elementwise activation → a new intermediate.
    pub fn activation(
        &mut self,
        plan: &mut PlanBuilder,
        act: Activation,
        x: Value,
        name: &str,
    ) -> Result<Value> {
        let shape = plan.shape(x).to_vec();
        let y = plan.temp(name, &shape)?;
        activation::activation(plan, act, x, y)?;
        self.mark(y, &[x], false);
        self.ops.push(Op::Act { act, x, y });
        Ok(y)
    }

    /// `a + b` → a new intermediate.
    pub fn add(&mut self, plan: &mut PlanBuilder, a: Value, b: Value, name: &str) -> Result<Value> {
        let shape = plan.shape(a).to_vec();
        let y = plan.temp(name, &shape)?;
        elementwise::add(plan, a, b, y)?;
        self.mark(y, &[a, b], false);
        self.ops.push(Op::Add { a, b, y });
        Ok(y)
    }

    /// Attention (`kernels::attention`) → a new intermediate [B, T, H·dh] (`desc.out` must be
    /// packed).
    pub fn attention(
        &mut self,
        plan: &mut PlanBuilder,
        desc: &AttentionDesc,
        (q, k, v): (Value, Value, Value),
        name: &str,
    ) -> Result<Value> {
        let w = desc.heads * desc.head_dim;
        let y = plan.temp(name, &[desc.batch, desc.t, w])?;
        attention::attention(plan, desc, q, k, v, y)?;
        self.mark(y, &[q, k, v], false);
        self.ops.push(Op::Attention {
            desc: *desc,
            q,
            k,
            v,
            y,
        });
        Ok(y)
    }

    /// `x` [B, R, C] → a new intermediate [B, C, R].
    pub fn transpose(&mut self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        let (batch, rows, cols) = batch_dims(plan, x, "transpose input")?;
        let y = plan.temp(name, &[batch, cols, rows])?;
        layout::transpose(plan, batch, rows, cols, x, y)?;
        self.mark(y, &[x], false);
        self.ops.push(Op::Transpose {
            batch,
            rows,
            cols,
            x,
            y,
        });
        Ok(y)
    }

    /// `x` [B, N, W] cut into consecutive token ranges of the given counts (which must sum to
    /// N) → one new intermediate [B, count, W] per part.
    pub fn split_tokens(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        counts: &[(usize, &str)],
    ) -> Result<Vec<Value>> {
        let (b, n, w) = batch_dims(plan, x, "token split input")?;
        let total: usize = counts.iter().map(|c| c.0).sum();
        if total != n || counts.iter().any(|c| c.0 == 0) {
            return Err(Error::Invalid(format!(
                "token split of `{}`: parts {:?} do not cover its {n} tokens",
                plan.name(x),
                counts.iter().map(|c| c.0).collect::<Vec<_>>()
            )));
        }
        let mut parts = Vec::new();
        let mut first = 0;
        for &(count, name) in counts {
            let y = plan.temp(name, &[b, count, w])?;
            layout::copy2d(plan, &token_rows(b, n, w, first, count, false), x, y)?;
            self.mark(y, &[x], false);
            parts.push((first, count, y));
            first += count;
        }
        let out = parts.iter().map(|p| p.2).collect();
        self.ops.push(Op::SplitTokens {
            x,
            width: w,
            tokens: n,
            parts,
        });
        Ok(out)
    }

    /// The mean over the token axis: `x` [B, T, W] → a new intermediate [B, 1, W];
    /// `weights` holds 1/T, \[T\].
    pub fn mean_tokens(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        weights: Value,
        name: &str,
    ) -> Result<Value> {
        let (b, t, w) = batch_dims(plan, x, "token mean input")?;
        let y = plan.temp(name, &[b, 1, w])?;
        matmul::matmul(plan, &mean_desc(b, t, w), weights, x, None, y)?;
        self.mark(y, &[x], false);
        self.ops.push(Op::MeanTokens { x, weights, y });
        Ok(y)
    }

    /// Patch embedding (`kernels::patch_embed`: stride = kernel = `patch`, `padding` zeros on
    /// every side) of `image` [B, C, H, W], which gets no gradient → a new intermediate
    /// [B, N, D]; `w_grad` is ∂L/∂W as a [D, C·p·p] view ([`ParamViews::grad_as`]).
    #[allow(clippy::too_many_arguments)]
    pub fn patch_embed(
        &mut self,
        plan: &mut PlanBuilder,
        image: Value,
        w: Param,
        w_grad: Value,
        b: Param,
        patch: usize,
        padding: usize,
        name: &str,
    ) -> Result<Value> {
        let s = plan.shape(image).to_vec();
        if s.len() != 4 || patch == 0 || s[2] + 2 * padding < patch || s[3] + 2 * padding < patch {
            return Err(Error::shape(
                name,
                "[B, C, H, W] and a patch size",
                format!("{s:?}"),
            ));
        }
        let (gh, gw) = crate::kernels::patch_embed::grid_size_padded(s[2], s[3], patch, padding);
        let d = plan.shape(w.value)[0];
        let y = plan.temp(name, &[s[0], gh * gw, d])?;
        crate::kernels::patch_embed::patch_embed(
            plan,
            image,
            w.value,
            Some(b.value),
            patch,
            padding,
            y,
        )?;
        self.live.insert(y);
        self.ops.push(Op::PatchEmbed {
            image,
            w_grad,
            b,
            patch,
            padding,
            y,
        });
        Ok(y)
    }

    /// `x + p` with `p` repeated over `x`'s leading elements (e.g. position embeddings [N, D]
    /// added to every image's [N, D]) → a new intermediate.
    pub fn add_broadcast(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        p: Value,
        name: &str,
    ) -> Result<Value> {
        let (n, period) = (
            plan.shape(x).iter().product::<usize>(),
            plan.shape(p).iter().product::<usize>(),
        );
        if period == 0 || n % period != 0 {
            return Err(Error::Invalid(format!(
                "`{name}`: {period} elements do not repeat over {n}"
            )));
        }
        let shape = plan.shape(x).to_vec();
        let y = plan.temp(name, &shape)?;
        elementwise::add(plan, x, p, y)?;
        self.mark(y, &[x, p], false);
        self.ops.push(Op::AddBroadcast { x, p, period, y });
        Ok(y)
    }

    /// Rows `first .. first + rows` of a parameter whose rows have `row_len` elements, as a new
    /// intermediate [rows, row_len]; its gradient is written into those rows of the
    /// parameter's gradient (a parameter used so must have every row taken exactly once).
    pub fn param_rows(
        &mut self,
        plan: &mut PlanBuilder,
        param: Param,
        (first, rows, row_len): (usize, usize, usize),
        name: &str,
    ) -> Result<Value> {
        let y = plan.temp(name, &[rows, row_len])?;
        layout::copy2d(
            plan,
            &rows_desc(first, rows, row_len, false),
            param.value,
            y,
        )?;
        self.live.insert(y);
        self.ops.push(Op::ParamRows {
            param,
            first,
            rows,
            row_len,
            y,
        });
        Ok(y)
    }

    /// `[row | x]` along the token axis: `row` (R rows of D: R · D elements, e.g. a cls token or
    /// WiLoR's 18 MANO query tokens) first for every batch item, then `x` [B, N, D] → a new
    /// intermediate [B, R + N, D]; `row`'s gradient is summed over the batch.
    pub fn prepend_row(
        &mut self,
        plan: &mut PlanBuilder,
        row: Value,
        x: Value,
        name: &str,
    ) -> Result<Value> {
        let (b, n, d) = batch_dims(plan, x, "token prepend input")?;
        let len = plan.shape(row).iter().product::<usize>();
        if len == 0 || len % d != 0 {
            return Err(Error::shape(
                name,
                format!("R rows of {d} (R ≥ 1)"),
                format!("{:?}", plan.shape(row)),
            ));
        }
        let r = len / d;
        let y = plan.temp(name, &[b, r + n, d])?;
        let first = CopyDesc {
            batch: b,
            rows: r,
            cols: d,
            from: Block {
                off: 0,
                batch_stride: 0,
                row_stride: d,
            },
            to: Block {
                off: 0,
                batch_stride: (r + n) * d,
                row_stride: d,
            },
        };
        layout::copy2d(plan, &first, row, y)?;
        layout::copy2d(plan, &token_rows(b, r + n, d, r, n, true), x, y)?;
        self.mark(y, &[row, x], false);
        self.ops.push(Op::PrependRow { row, x, y });
        Ok(y)
    }

    /// `x + s ⊙ branch`, layer-scale `s` \[C\] → a new intermediate.
    pub fn add_scaled(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        branch: Value,
        s: Param,
        name: &str,
    ) -> Result<Value> {
        let shape = plan.shape(x).to_vec();
        let y = plan.temp(name, &shape)?;
        elementwise::add_scaled(plan, x, branch, s.value, y)?;
        self.live.insert(y);
        self.ops.push(Op::AddScaled { x, branch, s, y });
        Ok(y)
    }

    /// SwiGLU of `h` [..., 2H] = [gate | up] → a new intermediate [..., H].
    pub fn swiglu(&mut self, plan: &mut PlanBuilder, h: Value, name: &str) -> Result<Value> {
        let mut shape = plan.shape(h).to_vec();
        match shape.last_mut() {
            Some(l) if *l % 2 == 0 => *l /= 2,
            _ => return Err(Error::shape(name, "[..., 2H]", format!("{shape:?}"))),
        }
        let y = plan.temp(name, &shape)?;
        activation::swiglu(plan, h, y)?;
        self.mark(y, &[h], false);
        self.ops.push(Op::SwiGlu { h, y });
        Ok(y)
    }

    /// Tokens `first .. first + count` of `x` [B, T, W] → a new intermediate [B, count, W].
    pub fn slice_tokens(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        first: usize,
        count: usize,
        name: &str,
    ) -> Result<Value> {
        let (b, t, w) = batch_dims(plan, x, "token slice input")?;
        if count == 0 || first + count > t {
            return Err(Error::Invalid(format!(
                "`{name}`: tokens {first}..{} of {t}",
                first + count
            )));
        }
        let y = plan.temp(name, &[b, count, w])?;
        layout::copy2d(plan, &token_rows(b, t, w, first, count, false), x, y)?;
        self.mark(y, &[x], false);
        self.ops.push(Op::SliceTokens { x, first, y });
        Ok(y)
    }

    /// `x`'s elements in order as a new intermediate of `shape` (e.g. the hand views' tokens
    /// [2B, S, D] in (frame, side) order as each frame's [B, 2S, D]).
    pub fn reshape(
        &mut self,
        plan: &mut PlanBuilder,
        x: Value,
        shape: &[usize],
        name: &str,
    ) -> Result<Value> {
        let n: usize = plan.shape(x).iter().product();
        if shape.iter().product::<usize>() != n {
            return Err(Error::shape(
                name,
                format!("a shape of {n} elements"),
                format!("{shape:?}"),
            ));
        }
        let y = plan.temp(name, shape)?;
        layout::copy2d(plan, &CopyDesc::flat(n), x, y)?;
        self.mark(y, &[x], false);
        self.ops.push(Op::Reshape { x, y });
        Ok(y)
    }

    /// Records the backward of every op, last to first, from the seeds `(value, ∂L/∂value)`.
    /// Every parameter must receive a gradient (else its gradient view would keep a stale
    /// value): an op whose output no seed reaches is an error naming the output.
    pub fn backward(&self, plan: &mut PlanBuilder, seeds: &[(Value, Value)]) -> Result<()> {
        let mut grads: HashMap<Value, Value> = HashMap::new();
        for &(v, g) in seeds {
            add_grad(plan, &mut grads, v, g)?;
        }
        for op in self.ops.iter().rev() {
            self.op_backward(plan, op, &mut grads)?;
        }
        Ok(())
    }

    fn op_backward(
        &self,
        plan: &mut PlanBuilder,
        op: &Op,
        grads: &mut HashMap<Value, Value>,
    ) -> Result<()> {
        let need = |v: Value| self.needs_grad(v);
        let dy_of = |plan: &PlanBuilder, grads: &HashMap<Value, Value>, y: Value| {
            grads.get(&y).copied().ok_or_else(|| {
                Error::Invalid(format!(
                    "training backward: no gradient reaches `{}` (every parameter must feed \
                     the loss)",
                    plan.name(y)
                ))
            })
        };
        match op {
            Op::Linear { x, w, b, y } => {
                let dy = dy_of(plan, grads, *y)?;
                let dx = if need(*x) {
                    Some(grad_like(plan, *x)?)
                } else {
                    None
                };
                let g = LinearGrads {
                    dx,
                    dw: Some(w.grad),
                    db: b.map(|b| b.grad),
                };
                linear_backward::linear_backward(plan, *x, w.value, dy, g, GradMode::Write)?;
                if let Some(dx) = dx {
                    add_grad(plan, grads, *x, dx)?;
                }
            }
            Op::LayerNorm { x, g, b, eps, y } => {
                let dy = dy_of(plan, grads, *y)?;
                let dx = grad_like(plan, *x)?;
                layernorm_backward::layernorm_backward(
                    plan, *x, g.value, *eps, dy, dx, g.grad, b.grad,
                )?;
                if need(*x) {
                    add_grad(plan, grads, *x, dx)?;
                }
            }
            Op::Act { act, x, y } => {
                if !need(*x) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                let dx = grad_like(plan, *x)?;
                activation_backward::activation_backward(plan, *act, *x, dy, dx)?;
                add_grad(plan, grads, *x, dx)?;
            }
            Op::Add { a, b, y } => {
                let dy = dy_of(plan, grads, *y)?;
                for v in [*a, *b] {
                    if need(v) {
                        add_grad(plan, grads, v, dy)?;
                    }
                }
            }
            Op::Attention { desc, q, k, v, y } => {
                if ![*q, *k, *v].iter().any(|&v| need(v)) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                // One gradient tensor per distinct input, shared by the parts that live in it
                // (a packed [q | k | v] projection gets one, fully written).
                let mut distinct: Vec<(Value, Value)> = Vec::new();
                for &v in [q, k, v] {
                    if !distinct.iter().any(|d| d.0 == v) {
                        let g = grad_like(plan, v)?;
                        distinct.push((v, g));
                    }
                }
                let g_of = |v: Value| distinct.iter().find(|d| d.0 == v).map(|d| d.1);
                let (dq, dk, dv) = (
                    g_of(*q).expect("listed"),
                    g_of(*k).expect("listed"),
                    g_of(*v).expect("listed"),
                );
                attention_backward::attention_backward(
                    plan,
                    desc,
                    &GradRows::like_inputs(desc),
                    *q,
                    *k,
                    *v,
                    dy,
                    dq,
                    dk,
                    dv,
                )?;
                for (v, g) in distinct {
                    if need(v) {
                        add_grad(plan, grads, v, g)?;
                    }
                }
            }
            Op::Transpose {
                batch,
                rows,
                cols,
                x,
                y,
            } => {
                if !need(*x) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                let dx = grad_like(plan, *x)?;
                layout::transpose(plan, *batch, *cols, *rows, dy, dx)?;
                add_grad(plan, grads, *x, dx)?;
            }
            Op::SplitTokens {
                x,
                width,
                tokens,
                parts,
            } => {
                if !need(*x) {
                    return Ok(());
                }
                let b = plan.shape(*x)[0];
                let dx = grad_like(plan, *x)?;
                for &(first, count, y) in parts {
                    let dy = dy_of(plan, grads, y)?;
                    let d = token_rows(b, *tokens, *width, first, count, true);
                    layout::copy2d(plan, &d, dy, dx)?;
                }
                add_grad(plan, grads, *x, dx)?;
            }
            Op::PatchEmbed {
                image,
                w_grad,
                b,
                patch,
                padding,
                y,
            } => {
                let dy = dy_of(plan, grads, *y)?;
                // ∂W = dyᵀ · im2col(image) through the Linear weight-gradient kernel (on
                // llvmpipe several times faster than the direct patch_embed_backward kernel).
                let (bn, d) = (plan.shape(dy)[0] * plan.shape(dy)[1], plan.shape(dy)[2]);
                let kk = plan.shape(*w_grad)[1];
                let cols = plan.temp("patch columns", &[bn, kk])?;
                crate::kernels::patch_embed::im2col(plan, *image, *patch, *padding, cols)?;
                let dy2 = plan.temp("∂L/∂patch tokens (rows)", &[bn, d])?;
                layout::copy2d(plan, &CopyDesc::flat(bn * d), dy, dy2)?;
                linear_backward::linear_backward_weight(plan, dy2, cols, *w_grad, GradMode::Write)?;
                crate::kernels::patch_embed_backward::bias_grad(plan, dy, b.grad)?;
            }
            Op::AddBroadcast { x, p, period, y } => {
                let dy = dy_of(plan, grads, *y)?;
                if need(*x) {
                    add_grad(plan, grads, *x, dy)?;
                }
                if need(*p) {
                    let n: usize = plan.shape(dy).iter().product();
                    let rows = plan.temp("∂L/∂(broadcast rows)", &[n / period, *period])?;
                    layout::copy2d(plan, &CopyDesc::flat(n), dy, rows)?;
                    let dp = grad_like(plan, *p)?;
                    linear_backward::linear_backward_bias(plan, rows, dp, GradMode::Write)?;
                    add_grad(plan, grads, *p, dp)?;
                }
            }
            Op::ParamRows {
                param,
                first,
                rows,
                row_len,
                y,
            } => {
                let dy = dy_of(plan, grads, *y)?;
                layout::copy2d(
                    plan,
                    &rows_desc(*first, *rows, *row_len, true),
                    dy,
                    param.grad,
                )?;
            }
            Op::PrependRow { row, x, y } => {
                let dy = dy_of(plan, grads, *y)?;
                let (b, t, d) = batch_dims(plan, *y, "token prepend output")?;
                let r = plan.shape(*row).iter().product::<usize>() / d;
                if need(*x) {
                    let dx = grad_like(plan, *x)?;
                    layout::copy2d(plan, &token_rows(b, t, d, r, t - r, false), dy, dx)?;
                    add_grad(plan, grads, *x, dx)?;
                }
                if need(*row) {
                    let firsts = plan.temp("∂L/∂(prepended rows)", &[b, r * d])?;
                    layout::copy2d(plan, &token_rows(b, t, d, 0, r, false), dy, firsts)?;
                    let dr = grad_like(plan, *row)?;
                    linear_backward::linear_backward_bias(plan, firsts, dr, GradMode::Write)?;
                    add_grad(plan, grads, *row, dr)?;
                }
            }
            Op::AddScaled { x, branch, s, y } => {
                let dy = dy_of(plan, grads, *y)?;
                if need(*x) {
                    add_grad(plan, grads, *x, dy)?;
                }
                let db = if need(*branch) {
                    Some(grad_like(plan, *branch)?)
                } else {
                    None
                };
                activation_backward::layer_scale_backward(
                    plan,
                    *branch,
                    s.value,
                    dy,
                    db,
                    Some(s.grad),
                    GradMode::Write,
                )?;
                if let Some(db) = db {
                    add_grad(plan, grads, *branch, db)?;
                }
            }
            Op::SwiGlu { h, y } => {
                if !need(*h) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                let dh = grad_like(plan, *h)?;
                activation_backward::swiglu_backward(plan, *h, dy, dh)?;
                add_grad(plan, grads, *h, dh)?;
            }
            Op::SliceTokens { x, first, y } => {
                if !need(*x) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                let (b, t, w) = batch_dims(plan, *x, "token slice input")?;
                let count = plan.shape(*y)[1];
                let dx = grad_like(plan, *x)?;
                crate::kernels::optim::zero_grads(plan, dx)?;
                layout::copy2d(plan, &token_rows(b, t, w, *first, count, true), dy, dx)?;
                add_grad(plan, grads, *x, dx)?;
            }
            Op::Reshape { x, y } => {
                if !need(*x) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                let dx = grad_like(plan, *x)?;
                let n = plan.shape(*x).iter().product();
                layout::copy2d(plan, &CopyDesc::flat(n), dy, dx)?;
                add_grad(plan, grads, *x, dx)?;
            }
            Op::MeanTokens { x, weights, y } => {
                if !need(*x) {
                    return Ok(());
                }
                let dy = dy_of(plan, grads, *y)?;
                let (b, t, w) = batch_dims(plan, *x, "token mean input")?;
                let dx = plan.temp(&format!("∂L/∂{}", plan.name(*x)), &[b, t, w])?;
                // ∂x[b, t, :] = weights[t] · ∂y[b, :]: an outer product per batch item.
                let d = MatmulDesc {
                    m: t,
                    n: w,
                    k: 1,
                    batch_outer: b,
                    batch_inner: 1,
                    b_layout: BLayout::KN,
                    a: Strides {
                        row_stride: 1,
                        ..Default::default()
                    },
                    b: Strides {
                        row_stride: w,
                        batch_outer: w,
                        ..Default::default()
                    },
                    c: Strides::contiguous(t, w),
                    bias_off: 0,
                };
                matmul::matmul(plan, &d, *weights, dy, None, dx)?;
                add_grad(plan, grads, *x, dx)?;
            }
        }
        Ok(())
    }
}

/// A new intermediate shaped like `x`, named as its gradient.
fn grad_like(plan: &mut PlanBuilder, x: Value) -> Result<Value> {
    let shape = plan.shape(x).to_vec();
    let name = format!("∂L/∂{}", plan.name(x));
    plan.temp(&name, &shape)
}

/// Adds `g` into the gradient of `v`: the first contribution is taken as is, later ones are
/// summed into a new intermediate.
fn add_grad(
    plan: &mut PlanBuilder,
    grads: &mut HashMap<Value, Value>,
    v: Value,
    g: Value,
) -> Result<()> {
    if plan.shape(v).iter().product::<usize>() != plan.shape(g).iter().product::<usize>() {
        return Err(Error::shape(
            format!("gradient of `{}`", plan.name(v)),
            format!("{:?}", plan.shape(v)),
            format!("{:?}", plan.shape(g)),
        ));
    }
    let sum = match grads.get(&v) {
        None => g,
        Some(&prev) => {
            let s = grad_like(plan, v)?;
            elementwise::add(plan, prev, g, s)?;
            s
        }
    };
    grads.insert(v, sum);
    Ok(())
}

/// Copy of tokens `first .. first + count` of `[b, n, w]` into a `[b, count, w]` tensor
/// (`back`: the other way).
fn token_rows(b: usize, n: usize, w: usize, first: usize, count: usize, back: bool) -> CopyDesc {
    let whole = Block {
        off: first * w,
        batch_stride: n * w,
        row_stride: w,
    };
    let part = Block {
        off: 0,
        batch_stride: count * w,
        row_stride: w,
    };
    let (from, to) = if back { (part, whole) } else { (whole, part) };
    CopyDesc {
        batch: b,
        rows: count,
        cols: w,
        from,
        to,
    }
}

/// Rows `first .. first + rows` (of `row_len`) of a flat parameter into a [rows, row_len]
/// tensor (`back`: the other way).
fn rows_desc(first: usize, rows: usize, row_len: usize, back: bool) -> CopyDesc {
    let whole = Block {
        off: first * row_len,
        batch_stride: 0,
        row_stride: row_len,
    };
    let part = Block {
        off: 0,
        batch_stride: 0,
        row_stride: row_len,
    };
    let (from, to) = if back { (part, whole) } else { (whole, part) };
    CopyDesc {
        batch: 1,
        rows,
        cols: row_len,
        from,
        to,
    }
}

/// `y[b] = weightsᵀ · x[b]` for `x` [B, T, W], `weights` \[T\], `y` [B, 1, W].
fn mean_desc(b: usize, t: usize, w: usize) -> MatmulDesc {
    MatmulDesc {
        m: 1,
        n: w,
        k: t,
        batch_outer: b,
        batch_inner: 1,
        b_layout: BLayout::KN,
        a: Strides {
            row_stride: t,
            ..Default::default()
        },
        b: Strides {
            row_stride: w,
            batch_outer: t * w,
            ..Default::default()
        },
        c: Strides {
            row_stride: w,
            batch_outer: w,
            ..Default::default()
        },
        bias_off: 0,
    }
}
