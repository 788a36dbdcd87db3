//! torch `Linear` (`y = x · Wᵀ + b`) on contiguous operands, with the kernel variant chosen
//! for the adapter when the plan is built:
//!
//! | variant | where | shader |
//! | --- | --- | --- |
//! | [`LinearVariant::Subgroup8`] | CPU adapters with 8-lane subgroups (lavapipe, AVX2) | `linear_subgroup.wgsl` |
//! | [`LinearVariant::RegisterBlocked`] | other CPU adapters | `linear.wgsl` |
//! | [`LinearVariant::Tiled`] | GPUs | `matmul.wgsl` (32 × 32 tiles, 4 × 4 per thread) |
//!
//! `linear.wgsl` and `linear_subgroup.wgsl` are not in `shaders/`: `build.rs` generates them
//! (fully unrolled, see `shaders/gen_linear.rs`) into `OUT_DIR`, with their tile parameters.
//!
//! `HOPGPU_LINEAR=subgroup8|register|tiled` overrides the choice (for measurements).

use super::matmul::{self, BLayout, MatmulDesc, Strides};
use super::{check_f32, check_numel, check_u32, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, Gpu, KernelSpec, PlanBuilder, Value};

/// `linear.wgsl`, generated at build time by `shaders/gen_linear.rs` (`build.rs`).
pub const SOURCE: &str = include_str!(concat!(env!("OUT_DIR"), "/linear.wgsl"));
/// `linear_subgroup.wgsl` (needs subgroups), generated like [`SOURCE`].
pub const SUBGROUP_SOURCE: &str = include_str!(concat!(env!("OUT_DIR"), "/linear_subgroup.wgsl"));

// `REGISTER_TILE` and `SUBGROUP_TILE`: (TILE_M, TILE_N) of the two generated kernels, written by
// `build.rs` from the same parameters as the shaders.
include!(concat!(env!("OUT_DIR"), "/linear_tiles.rs"));

const BINDINGS: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
    Access::Read,
];
const REGISTER: KernelSpec = KernelSpec {
    family: "linear",
    source: SOURCE,
    entry: "linear",
    bindings: BINDINGS,
};
const SUBGROUP: KernelSpec = KernelSpec {
    family: "linear_subgroup",
    source: SUBGROUP_SOURCE,
    entry: "linear_subgroup",
    bindings: BINDINGS,
};

/// Environment variable that forces a variant.
pub const VARIANT_ENV: &str = "HOPGPU_LINEAR";

/// A Linear kernel variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinearVariant {
    /// The general strided matmul: workgroup tiles, for GPUs.
    Tiled,
    /// 16 × 16 outputs per invocation, for CPU adapters.
    RegisterBlocked,
    /// A rows shared across an 8-lane subgroup, for CPU adapters with 8-lane subgroups.
    Subgroup8,
}

impl LinearVariant {
    /// Whether `gpu` can run this variant.
    pub fn supported(self, gpu: &Gpu) -> bool {
        match self {
            LinearVariant::Subgroup8 => {
                let i = gpu.adapter_info();
                gpu.has_subgroups() && i.subgroup_min_size == 8 && i.subgroup_max_size == 8
            }
            _ => true,
        }
    }

    /// The variant for this adapter (or the one `HOPGPU_LINEAR` names, when supported).
    pub fn for_adapter(gpu: &Gpu) -> LinearVariant {
        let forced = match std::env::var(VARIANT_ENV).as_deref() {
            Ok("subgroup8") => Some(LinearVariant::Subgroup8),
            Ok("register") => Some(LinearVariant::RegisterBlocked),
            Ok("tiled") => Some(LinearVariant::Tiled),
            _ => None,
        };
        if let Some(v) = forced.filter(|v| v.supported(gpu)) {
            return v;
        }
        if gpu.adapter_info().device_type != wgpu::DeviceType::Cpu {
            LinearVariant::Tiled
        } else if LinearVariant::Subgroup8.supported(gpu) {
            LinearVariant::Subgroup8
        } else {
            LinearVariant::RegisterBlocked
        }
    }

    /// Output tile of one workgroup (rows, columns).
    fn tile(self) -> (usize, usize) {
        match self {
            LinearVariant::Tiled => (32, 32),
            LinearVariant::RegisterBlocked => REGISTER_TILE,
            LinearVariant::Subgroup8 => SUBGROUP_TILE,
        }
    }
}

/// `out = x · Wᵀ + b` for `x` [..., K], `w` [N, K] (f32, f16 or bf16), `b` \[N\], `out` [..., N],
/// with the adapter's variant.
pub fn linear(
    plan: &mut PlanBuilder,
    x: Value,
    w: Value,
    b: Option<Value>,
    out: Value,
) -> Result<()> {
    let v = LinearVariant::for_adapter(plan.gpu());
    linear_with(plan, v, x, w, b, out)
}

/// [`linear`] with an explicit variant (tests and benchmarks compare them).
pub fn linear_with(
    plan: &mut PlanBuilder,
    variant: LinearVariant,
    x: Value,
    w: Value,
    b: Option<Value>,
    out: Value,
) -> Result<()> {
    let ws = plan.shape(w).to_vec();
    if ws.len() != 2 {
        return Err(Error::shape(
            format!("Linear weight `{}`", plan.name(w)),
            "[out, in]",
            format!("{ws:?}"),
        ));
    }
    let (n, k) = (ws[0], ws[1]);
    let xs = plan.shape(x).to_vec();
    if xs.last() != Some(&k) {
        return Err(Error::shape(
            format!(
                "Linear input `{}` (weight `{}`)",
                plan.name(x),
                plan.name(w)
            ),
            format!("[..., {k}]"),
            format!("{xs:?}"),
        ));
    }
    let m: usize = xs[..xs.len() - 1].iter().product();
    let os = plan.shape(out).to_vec();
    if os.last() != Some(&n) || os.iter().product::<usize>() != m * n {
        return Err(Error::shape(
            format!("Linear output `{}`", plan.name(out)),
            format!("[..., {n}] with {m} rows"),
            format!("{os:?}"),
        ));
    }
    if let Some(bv) = b {
        check_f32(plan, bv, "Linear bias")?;
        check_numel(plan, bv, "Linear bias", n)?;
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    if !variant.supported(plan.gpu()) {
        return Err(Error::Invalid(format!(
            "Linear variant {variant:?} is not supported on `{}`",
            plan.gpu().adapter_name()
        )));
    }
    let spec = match variant {
        LinearVariant::Tiled => {
            let desc = MatmulDesc {
                m,
                n,
                k,
                batch_outer: 1,
                batch_inner: 1,
                b_layout: BLayout::NK,
                a: Strides {
                    row_stride: k,
                    ..Default::default()
                },
                b: Strides {
                    row_stride: k,
                    ..Default::default()
                },
                c: Strides {
                    row_stride: n,
                    ..Default::default()
                },
                bias_off: 0,
            };
            return matmul::matmul(plan, &desc, x, w, b, out);
        }
        LinearVariant::RegisterBlocked => &REGISTER,
        LinearVariant::Subgroup8 => &SUBGROUP,
    };
    dispatch_blocked(plan, spec, variant, 1, [m, n, k], [0, 0, 0], x, w, b, out)
}

/// `batch` independent products `out[z] = a[z] · w[z]ᵀ` of contiguous `a` [batch, M, K],
/// `w` [batch, N, K] and `out` [batch, M, N] (e.g. per-head attention scores).
#[allow(clippy::too_many_arguments)]
pub fn batched_nt(
    plan: &mut PlanBuilder,
    variant: LinearVariant,
    batch: usize,
    m: usize,
    n: usize,
    k: usize,
    a: Value,
    w: Value,
    out: Value,
) -> Result<()> {
    if batch == 0 || m == 0 || n == 0 {
        return Ok(());
    }
    if k > 0 {
        super::check_extent(plan, a, "batched product A", batch * m * k - 1)?;
        super::check_extent(plan, w, "batched product B", batch * n * k - 1)?;
    }
    super::check_extent(plan, out, "batched product output", batch * m * n - 1)?;
    let spec = match variant {
        LinearVariant::Tiled => {
            let desc = MatmulDesc {
                m,
                n,
                k,
                batch_outer: batch,
                batch_inner: 1,
                b_layout: BLayout::NK,
                a: Strides {
                    row_stride: k,
                    batch_outer: m * k,
                    ..Default::default()
                },
                b: Strides {
                    row_stride: k,
                    batch_outer: n * k,
                    ..Default::default()
                },
                c: Strides {
                    row_stride: n,
                    batch_outer: m * n,
                    ..Default::default()
                },
                bias_off: 0,
            };
            return matmul::matmul(plan, &desc, a, w, None, out);
        }
        LinearVariant::RegisterBlocked => &REGISTER,
        LinearVariant::Subgroup8 => &SUBGROUP,
    };
    if !variant.supported(plan.gpu()) {
        return Err(Error::Invalid(format!(
            "Linear variant {variant:?} is not supported on `{}`",
            plan.gpu().adapter_name()
        )));
    }
    dispatch_blocked(
        plan,
        spec,
        variant,
        batch,
        [m, n, k],
        [m * k, m * n, n * k],
        a,
        w,
        None,
        out,
    )
}

/// Dispatches a register-blocked or subgroup kernel; `strides` = (A, C, W) batch strides.
#[allow(clippy::too_many_arguments)]
fn dispatch_blocked(
    plan: &mut PlanBuilder,
    spec: &KernelSpec,
    variant: LinearVariant,
    batch: usize,
    [m, n, k]: [usize; 3],
    strides: [usize; 3],
    x: Value,
    w: Value,
    b: Option<Value>,
    out: Value,
) -> Result<()> {
    check_f32(plan, x, "Linear input")?;
    check_f32(plan, out, "Linear output")?;
    let (tm, tn) = variant.tile();
    let u = check_u32;
    let p = words(&[
        u("m", m)?,
        u("n", n)?,
        u("k", k)?,
        b.is_some() as u32,
        u("A batch stride", strides[0])?,
        u("C batch stride", strides[1])?,
        u("W batch stride", strides[2])?,
        0,
    ]);
    let wg = [
        u("column tiles", n.div_ceil(tn))?,
        u("row tiles", m.div_ceil(tm))?,
        u("batch", batch)?,
    ];
    let dtype = plan.dtype(w).shader_code() as f64;
    let bias = b.unwrap_or(x);
    plan.dispatch(spec, &[("W_DTYPE", dtype)], &p, &[out, x, w, bias], wg)
}

/// CPU twin (f64 accumulation).
pub mod cpu {
    /// `x · Wᵀ + b` for `x` [M, K], `w` [N, K].
    pub fn linear(x: &[f32], w: &[f32], b: Option<&[f32]>, k: usize) -> Vec<f32> {
        let n = w.len() / k;
        let m = x.len() / k;
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut acc = b.map_or(0.0, |bv| bv[j] as f64);
                for t in 0..k {
                    acc += x[i * k + t] as f64 * w[j * k + t] as f64;
                }
                out[i * n + j] = acc as f32;
            }
        }
        out
    }
}
