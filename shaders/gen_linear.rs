//! Generates the WGSL of the torch Linear kernels (`linear.wgsl`, `linear_subgroup.wgsl`; any
//! M, N, K). `build.rs` writes them into `OUT_DIR` at build time, with the tile parameters
//! the crate embeds; `src/kernels/linear.rs` includes them from there. Edit this generator:
//! the WGSL exists only as its output.
//!
//! The kernels are fully unrolled on purpose: llvmpipe (lavapipe) keeps accumulators in
//! registers only when every index is a constant, and a loop-and-array version of the same
//! kernel measured 2-5x slower. So every accumulator is a named `var cI_J`, every row offset a
//! named `let`, and every FMA a line of its own — about 1.5k lines per kernel, which is why
//! they are generated rather than written.
//!
//! * [`register_blocked`]`(tm, tn, wx, wy)`, no subgroups: each invocation computes a `tm × tn`
//!   block; `TILE_M = wy·tm`, `TILE_N = wx·tn`, workgroup `(wx, wy, 1)`.
//! * [`subgroup`]`(rb, tn)`, subgroup broadcast (needs `Features::SUBGROUP` and 8-lane
//!   subgroups): each lane owns `8·rb` rows × `tn` columns; `TILE_M = 8·rb`, `TILE_N = 8·tn`,
//!   workgroup `(8, 1, 1)`.
//!
//! This file is a plain module with no dependencies, so that `build.rs` and the tests can both
//! include it with `#[path]`.

use std::fmt::Write as _;

/// Lanes of the subgroups the subgroup variant is written for (lavapipe on AVX2).
pub const SUBGROUP_LANES: u32 = 8;

/// `(TILE_M, TILE_N)`, the output tile of one workgroup of [`register_blocked`]`(tm, tn, wx, wy)`:
/// what the dispatch divides M and N by.
pub fn register_blocked_tile(tm: u32, tn: u32, wx: u32, wy: u32) -> (u32, u32) {
    (wy * tm, wx * tn)
}

/// `(TILE_M, TILE_N)` of [`subgroup`]`(rb, tn)`.
pub fn subgroup_tile(rb: u32, tn: u32) -> (u32, u32) {
    (SUBGROUP_LANES * rb, SUBGROUP_LANES * tn)
}

/// The register-blocked kernel, entry point `linear`: each invocation computes a `tm × tn`
/// block of C, workgroup `(wx, wy, 1)`. For CPU adapters without (8-lane) subgroups.
pub fn register_blocked(tm: u32, tn: u32, wx: u32, wy: u32) -> String {
    assert!(
        tm > 0 && tn > 0 && wx > 0 && wy > 0,
        "register_blocked({tm}, {tn}, {wx}, {wy}): every parameter must be positive"
    );
    // Per k step an invocation loads tm + tn vec4s and does 4·tm·tn FMAs.
    let header = format!(
        "\
// torch Linear: C[z](m, n) = sum_k A[z](m, k) * W[z](n, k) + bias[n], any M, N, K >= 1.
// A f32 rows [M, K]; W rows [N, K] stored f32, f16 or bf16 (W_DTYPE; two halves per 32-bit
// word, even element in the low half); C f32 [M, N].
//
// Register-blocked for CPU adapters. On llvmpipe every storage load is a per-lane scalar loop
// (~15 cycles per value for 8 lanes) while an FMA over 8 lanes is one instruction, so the
// kernel is load-bound: each invocation computes a {tm} x {tn} block so every loaded value feeds
// {fmas} FMAs per component. Workgroup ({wx}, {wy}, 1): llvmpipe packs SIMD lanes along x only.
// Workgroup-memory tiling does not help there (same load path). Out-of-range rows/columns are
// clamped for loads and masked at the store: no divergent branches in the inner loop.
",
        fmas = ratio(tm * tn, tm + tn),
    );
    Kernel {
        entry: "linear",
        header,
        generated_by: format!("register_blocked({tm}, {tn}, {wx}, {wy})"),
        tm,
        tn,
        wx,
        wy,
        rows: ARows::Own,
    }
    .wgsl()
}

/// The subgroup-broadcast kernel, entry point `linear_subgroup` (same contract and bindings as
/// [`register_blocked`]): lane `l` of an 8-lane subgroup loads rows `r0 + l + 8·r` of A for
/// `r < rb` and broadcasts them, and owns `tn` columns of the subgroup's `8·rb` rows. Needs
/// `Features::SUBGROUP` and subgroups of exactly 8 lanes.
pub fn subgroup(rb: u32, tn: u32) -> String {
    assert!(
        rb > 0 && tn > 0,
        "subgroup({rb}, {tn}): every parameter must be positive"
    );
    let lanes = SUBGROUP_LANES;
    let rows = lanes * rb;
    // The rows lane l loads: r0 + l, then +8, +16, ... (one per A register).
    let row_list: String = (0..rb)
        .map(|r| match r {
            0 => "r0 + l".to_string(),
            _ => format!("+{}", r * lanes),
        })
        .collect::<Vec<_>>()
        .join(", ");
    // Per k step a lane loads rb + tn vec4s and does 4·(8·rb)·tn FMAs.
    let header = format!(
        "\
// Subgroup variant of linear.wgsl (same contract and bindings) for adapters whose subgroups
// are exactly {lanes} lanes (lavapipe on AVX2). Each lane owns {tn} output columns; the tile's {rows} rows of
// A are loaded cooperatively (lane l loads rows {row_list}) and shared with
// subgroupBroadcast (llvmpipe: a lane extract), so each A value is loaded once per subgroup:
// {fmas} FMAs per loaded component instead of 8. Needs Features::SUBGROUP; naga 30 accepts the
// builtins without an `enable` directive once the device has the feature.
",
        fmas = ratio(rows * tn, rb + tn),
    );
    Kernel {
        entry: "linear_subgroup",
        header,
        generated_by: format!("subgroup({rb}, {tn})"),
        tm: rows,
        tn,
        wx: lanes,
        wy: 1,
        rows: ARows::Broadcast { rb },
    }
    .wgsl()
}

/// `num / den` as the header states it: exact, or `~` and rounded.
fn ratio(num: u32, den: u32) -> String {
    if num % den == 0 {
        (num / den).to_string()
    } else {
        format!("~{}", (num as f64 / den as f64).round())
    }
}

/// How an invocation gets the A rows of its block.
#[derive(Clone, Copy)]
enum ARows {
    /// It loads all `tm` rows itself.
    Own,
    /// Lane `l` loads `rb` rows (`l`, `l + 8`, ...) and the subgroup broadcasts them, so each
    /// lane sees all `8·rb`.
    Broadcast { rb: u32 },
}

/// Everything the two variants' WGSL is made from.
struct Kernel {
    entry: &'static str,
    /// The comment that opens the file, explaining the variant.
    header: String,
    /// The generator call, for the `GENERATED` line.
    generated_by: String,
    /// Rows and columns of C per invocation.
    tm: u32,
    tn: u32,
    /// Workgroup size.
    wx: u32,
    wy: u32,
    rows: ARows,
}

/// Appends one line (format arguments as `writeln!`) to a `String`.
macro_rules! emit {
    ($out:expr) => {
        writeln!($out).expect("writing to a String cannot fail")
    };
    ($out:expr, $($fmt:tt)*) => {
        writeln!($out, $($fmt)*).expect("writing to a String cannot fail")
    };
}

impl Kernel {
    /// A registers each invocation loads per k step.
    fn a_loads(&self) -> u32 {
        match self.rows {
            ARows::Own => self.tm,
            ARows::Broadcast { rb } => rb,
        }
    }

    fn wgsl(&self) -> String {
        let (tm, tn, wx, wy) = (self.tm, self.tn, self.wx, self.wy);
        let (tile_m, tile_n) = (wy * tm, wx * tn);
        let mut out = self.header.clone();
        emit!(out, "//");
        emit!(
            out,
            "// GENERATED by shaders/gen_linear.rs {} -- edit the generator, not this file.",
            self.generated_by
        );
        emit!(
            out,
            "// TILE_M = {tile_m}, TILE_N = {tile_n}, workgroup_size({wx}, {wy}, 1)"
        );
        emit!(
            out,
            "// dispatch: (ceil(N / {tile_n}), ceil(M / {tile_m}), batch)"
        );
        out.push_str(PRELUDE);
        emit!(out);
        emit!(out);

        let lane = match self.rows {
            ARows::Own => "",
            ARows::Broadcast { .. } => ", @builtin(subgroup_invocation_id) lane: u32",
        };
        emit!(out, "@compute @workgroup_size({wx}, {wy}, 1)");
        emit!(
            out,
            "fn {}(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>{lane}) {{",
            self.entry
        );
        emit!(out, "    let z = wg.z;");
        emit!(out, "    let row0 = (wg.y * {wy}u + lid.y) * {tm}u;");
        emit!(out, "    let col0 = (wg.x * {wx}u + lid.x) * {tn}u;");
        emit!(out, "    let K = p.k;");
        emit!(out, "    let abase = z * p.a_batch_stride;");
        emit!(out, "    let wbase = z * p.w_batch_stride;");
        // Clamped row/column starts: out-of-range rows and columns read valid memory, and their
        // results are discarded at the store, so the inner loop has no branches.
        for r in 0..self.a_loads() {
            match self.rows {
                ARows::Own => emit!(
                    out,
                    "    let ar{r} = abase + min(row0 + {r}u, p.m - 1u) * K;"
                ),
                ARows::Broadcast { .. } => emit!(
                    out,
                    "    let ar{r} = abase + min(row0 + {}u + lane, p.m - 1u) * K;",
                    r * SUBGROUP_LANES
                ),
            }
        }
        for j in 0..tn {
            emit!(
                out,
                "    let wr{j} = wbase + min(col0 + {j}u, p.n - 1u) * K;"
            );
        }
        for i in 0..tm {
            for j in 0..tn {
                emit!(out, "    var c{i}_{j}: f32 = 0.0;");
            }
        }

        emit!(out, "    let K4 = K & ~3u;");
        emit!(
            out,
            "    // uniform branch: 16-bit W rows start on a word boundary iff K and the batch stride are even"
        );
        emit!(
            out,
            "    if (W_DTYPE == 0u || ((K | p.w_batch_stride) & 1u) == 0u) {{"
        );
        emit!(out, "        for (var k = 0u; k < K4; k += 4u) {{");
        self.k_step(
            &mut out,
            "            ",
            |r| format!("a_vec4({r} + k)"),
            |r| format!("w_vec4_even({r} + k)"),
        );
        emit!(out, "        }}");
        emit!(out, "    }} else {{");
        emit!(out, "        for (var k = 0u; k < K4; k += 4u) {{");
        self.k_step(
            &mut out,
            "            ",
            |r| format!("a_vec4({r} + k)"),
            |r| format!("w_vec4_any({r} + k)"),
        );
        emit!(out, "        }}");
        emit!(out, "    }}");
        emit!(
            out,
            "    // K % 4 tail: one element at a time, zero-padded to vec4"
        );
        emit!(out, "    for (var k = K4; k < K; k += 1u) {{");
        self.k_step(
            &mut out,
            "        ",
            |r| format!("vec4<f32>(a[{r} + k], 0.0, 0.0, 0.0)"),
            |r| format!("vec4<f32>(w_elem({r} + k), 0.0, 0.0, 0.0)"),
        );
        emit!(out, "    }}");

        emit!(out, "    let cbase = z * p.c_batch_stride;");
        for j in 0..tn {
            emit!(
                out,
                "    let bj{j} = select(0.0, bias[min(col0 + {j}u, p.n - 1u)], p.has_bias != 0u);"
            );
        }
        for i in 0..tm {
            emit!(out, "    if (row0 + {i}u < p.m) {{");
            for j in 0..tn {
                emit!(
                    out,
                    "        if (col0 + {j}u < p.n) {{ c[cbase + (row0 + {i}u) * p.n + col0 + {j}u] = c{i}_{j} + bj{j}; }}"
                );
            }
            emit!(out, "    }}");
        }
        emit!(out, "}}");
        out
    }

    /// One k step of 4 (or, in the tail, 1 zero-padded) elements: load the A and W vec4s with
    /// `a_load` / `w_load` (given the row-offset variable's name), then accumulate every
    /// `c{i}_{j}` with 4 chained FMAs.
    fn k_step(
        &self,
        out: &mut String,
        ind: &str,
        a_load: impl Fn(&str) -> String,
        w_load: impl Fn(&str) -> String,
    ) {
        for r in 0..self.a_loads() {
            emit!(out, "{ind}let av{r} = {};", a_load(&format!("ar{r}")));
        }
        for j in 0..self.tn {
            emit!(out, "{ind}let wv{j} = {};", w_load(&format!("wr{j}")));
        }
        // c{i}_{j} += dot(x, wv{j}), as 4 chained FMAs.
        let fma = |out: &mut String, ind: &str, x: &str, i: u32, j: u32| {
            emit!(
                out,
                "{ind}c{i}_{j} = fma({x}.w, wv{j}.w, fma({x}.z, wv{j}.z, fma({x}.y, wv{j}.y, fma({x}.x, wv{j}.x, c{i}_{j}))));"
            )
        };
        match self.rows {
            ARows::Own => {
                for i in 0..self.tm {
                    for j in 0..self.tn {
                        fma(out, ind, &format!("av{i}"), i, j);
                    }
                }
            }
            // Row i = 8·r + l of the block is lane l's register av{r}: a lane extract on
            // llvmpipe, so each A value costs one load per subgroup.
            ARows::Broadcast { rb } => {
                let inner = format!("{ind}  ");
                for r in 0..rb {
                    for l in 0..SUBGROUP_LANES {
                        let i = r * SUBGROUP_LANES + l;
                        emit!(out, "{ind}{{ let x = subgroupBroadcast(av{r}, {l}u);");
                        for j in 0..self.tn {
                            fma(out, &inner, "x", i, j);
                        }
                        emit!(out, "{ind}}}");
                    }
                }
            }
        }
    }
}

/// The parameter block, bindings and W decoding helpers: the same for every tiling.
const PRELUDE: &str = "\
struct Params { m: u32, n: u32, k: u32, has_bias: u32,
                a_batch_stride: u32, c_batch_stride: u32, w_batch_stride: u32, _pad: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> c: array<f32>;
@group(0) @binding(2) var<storage, read> a: array<f32>;
@group(0) @binding(3) var<storage, read> w: array<u32>;
@group(0) @binding(4) var<storage, read> bias: array<f32>;
override W_DTYPE: u32 = 0u;   // 0 = f32, 1 = f16, 2 = bf16

// IEEE half bits -> f32 by hand (`unpack2x16float` needs a capability not every adapter has).
fn half_to_f32(h: u32) -> f32 {
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1fu;
    let m = h & 0x3ffu;
    let normal = bitcast<f32>(sign | ((e + 112u) << 23u) | (m << 13u));
    let sub = select(1.0, -1.0, sign != 0u) * f32(m) * 5.9604644775390625e-8;
    let special = bitcast<f32>(sign | 0x7f800000u | (m << 13u));
    return select(select(normal, special, e == 31u), sub, e == 0u);
}

// one 32-bit word = two halves (low half = even element)
fn pair_to_f32(wd: u32) -> vec2<f32> {
    if (W_DTYPE == 1u) { return vec2<f32>(half_to_f32(wd & 0xffffu), half_to_f32(wd >> 16u)); }
    return vec2<f32>(bitcast<f32>(wd << 16u), bitcast<f32>(wd & 0xffff0000u));
}
// element e of W, any alignment
fn w_elem(e: u32) -> f32 {
    if (W_DTYPE == 0u) { return bitcast<f32>(w[e]); }
    let wd = w[e >> 1u];
    let h = select(wd & 0xffffu, wd >> 16u, (e & 1u) == 1u);
    if (W_DTYPE == 1u) { return half_to_f32(h); }
    return bitcast<f32>(h << 16u);
}
// W[e..e+4]; for half types requires e even (then it is 2 word loads instead of 4)
fn w_vec4_even(e: u32) -> vec4<f32> {
    if (W_DTYPE == 0u) {
        return vec4<f32>(bitcast<f32>(w[e]), bitcast<f32>(w[e + 1u]), bitcast<f32>(w[e + 2u]), bitcast<f32>(w[e + 3u]));
    }
    let i = e >> 1u;
    return vec4<f32>(pair_to_f32(w[i]), pair_to_f32(w[i + 1u]));
}
// W[e..e+4], any alignment (used only when K or w_batch_stride is odd and W is 16-bit)
fn w_vec4_any(e: u32) -> vec4<f32> {
    return vec4<f32>(w_elem(e), w_elem(e + 1u), w_elem(e + 2u), w_elem(e + 3u));
}
// A[e..e+4]: scalar loads, so no alignment requirement on K
fn a_vec4(e: u32) -> vec4<f32> { return vec4<f32>(a[e], a[e + 1u], a[e + 2u], a[e + 3u]); }
";
