// General batched matrix product with strides:
//   C[z](m, n) = Σ_k A[z](m, k) · B[z](n, k) + bias[n]          (flags bit 1 clear: B is [N, K])
//   C[z](m, n) = Σ_k A[z](m, k) · B[z](k, n) + bias[n]          (flags bit 1 set:   B is [K, N])
// Each operand is addressed as off + z_outer·bs_outer + z_inner·bs_inner + row·rs + col, with
// z = workgroup_id.z = z_outer · inner + z_inner, so per-(batch, head) slices of packed
// projections need no copies. B may be f32, f16 or bf16 (W_DTYPE). This is the flexible
// variant; contiguous Linear layers use `linear.wgsl`.

struct Params {
    m: u32, n: u32, k: u32, flags: u32,        // flags: bit 0 bias, bit 1 B is [K, N]
    a_off: u32, a_rs: u32, a_bso: u32, a_bsi: u32,
    b_off: u32, b_rs: u32, b_bso: u32, b_bsi: u32,
    c_off: u32, c_rs: u32, c_bso: u32, c_bsi: u32,
    inner: u32, bias_off: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> c: array<f32>;
@group(0) @binding(2) var<storage, read> a: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<u32>;
@group(0) @binding(4) var<storage, read> bias: array<f32>;

override W_DTYPE: u32 = 0u;   // 0 f32, 1 f16, 2 bf16 (two halves per word, even element low)

// IEEE half bits → f32, by hand: `unpack2x16float` needs a capability that not every
// adapter has. Subnormals are scaled explicitly so a flush-to-zero device keeps them.
fn half_to_f32(h: u32) -> f32 {
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1fu;
    let m = h & 0x3ffu;
    let normal = bitcast<f32>(sign | ((e + 112u) << 23u) | (m << 13u));
    let sub = select(1.0, -1.0, sign != 0u) * f32(m) * 5.9604644775390625e-8;
    let special = bitcast<f32>(sign | 0x7f800000u | (m << 13u));
    return select(select(normal, special, e == 31u), sub, e == 0u);
}

fn load_b(i: u32) -> f32 {
    if (W_DTYPE == 0u) { return bitcast<f32>(b[i]); }
    let word = b[i >> 1u];
    let half = select(word & 0xffffu, word >> 16u, (i & 1u) == 1u);
    if (W_DTYPE == 1u) { return half_to_f32(half); }
    return bitcast<f32>(half << 16u);
}

// 8×8 threads, 4×4 outputs each, interleaved by 8 so neighbouring lanes touch neighbouring
// columns. Out-of-range rows/columns are clamped for the loads and dropped at the store,
// which keeps the inner loop free of branches.
@compute @workgroup_size(8, 8)
fn matmul(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) l: vec3<u32>) {
    let zo = wg.z / p.inner;
    let zi = wg.z % p.inner;
    let a_base = p.a_off + zo * p.a_bso + zi * p.a_bsi;
    let b_base = p.b_off + zo * p.b_bso + zi * p.b_bsi;
    let c_base = p.c_off + zo * p.c_bso + zi * p.c_bsi;
    let kn = (p.flags & 2u) != 0u;
    var a_row: array<u32, 4>;
    var b_step: u32;
    var b_col: array<u32, 4>;
    for (var i = 0u; i < 4u; i++) {
        let r = min(wg.y * 32u + l.y + 8u * i, p.m - 1u);
        a_row[i] = a_base + r * p.a_rs;
        let cc = min(wg.x * 32u + l.x + 8u * i, p.n - 1u);
        b_col[i] = b_base + select(cc * p.b_rs, cc, kn);
    }
    b_step = select(1u, p.b_rs, kn);
    var acc: array<f32, 16>;
    for (var i = 0u; i < 16u; i++) { acc[i] = 0.0; }
    for (var kk = 0u; kk < p.k; kk++) {
        let bo = kk * b_step;
        let b0 = load_b(b_col[0] + bo);
        let b1 = load_b(b_col[1] + bo);
        let b2 = load_b(b_col[2] + bo);
        let b3 = load_b(b_col[3] + bo);
        for (var i = 0u; i < 4u; i++) {
            let av = a[a_row[i] + kk];
            acc[i * 4u] += av * b0;
            acc[i * 4u + 1u] += av * b1;
            acc[i * 4u + 2u] += av * b2;
            acc[i * 4u + 3u] += av * b3;
        }
    }
    let has_bias = (p.flags & 1u) != 0u;
    for (var i = 0u; i < 4u; i++) {
        let r = wg.y * 32u + l.y + 8u * i;
        if (r >= p.m) { continue; }
        for (var j = 0u; j < 4u; j++) {
            let cc = wg.x * 32u + l.x + 8u * j;
            if (cc >= p.n) { continue; }
            var v = acc[i * 4u + j];
            if (has_bias) { v += bias[p.bias_off + cc]; }
            c[c_base + r * p.c_rs + cc] = v;
        }
    }
}
