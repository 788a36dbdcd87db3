// Soft silhouette forward and hard mask over the binned faces (after soft_common.wgsl; bins
// from soft_bin.wgsl; PyTorch3D semantics, units in src/render/soft.rs).
//
// soft_silhouette: one invocation per pixel column of an 8 × 8 tile, its eight pixels as two
// vec4 (so each face is loaded once for eight pixels). Per pixel it counts the candidates and
// multiplies Π (1 − p_k), p_k = sigmoid(−d_k / σ), over all of them; order does not matter while
// there are at most k. A pixel with more goes to the spill list for soft_select, which keeps
// exactly the k nearest by (depth, face index) as PyTorch3D's sort does (spill entries are
// four rows of a column, so that soft_select too tests each loaded face on four pixels).
//
// Per pixel it writes α = 1 − Π (1 − p_k) and, for the backward, state [B, H, W, 4] = (Π (1 − p_k),
// depth key and face of the k-th nearest candidate — NONE, NONE when all are kept —, 0; the
// backward fills the last word).

@group(0) @binding(1) var<storage, read_write> alpha: array<f32>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read> offsets: array<u32>;
@group(0) @binding(5) var<storage, read> lists: array<u32>;
@group(0) @binding(6) var<storage, read_write> state: array<vec4<f32>>;
// Top pixels (m · H · W + y · W + x, y a multiple of 4) of the four-row column pieces holding
// a pixel with more than k candidates, counted in counts[B · T].
@group(0) @binding(7) var<storage, read_write> spill: array<u32>;

// Invocations per workgroup: LANES / 8 tiles (8 on CPU adapters, where a workgroup is one
// SIMD vector and a face load costs per lane; more on GPUs).
override LANES: u32 = 8u;
// llvmpipe ends any loop after 65535 iterations, so long face loops run in chunks.
const CHUNK: u32 = 16384u;

// The faces of one tile: list entries start.., or every face when its list did not fit.
struct Span { start: u32, n: u32, all: bool }

fn span(m: u32, t: u32) -> Span {
    let i = m * p.tiles_x * p.tiles_y + t;
    let o = offsets[i];
    let all = o == NONE;
    return Span(m * p.capacity + select(o, 0u, all), select(atomicLoad(&counts[i]), p.faces, all), all);
}

fn face_at(s: Span, i: u32) -> u32 {
    return select(lists[s.start + i], i, s.all);
}

// 1 + exp(−d / σ) = 1 / (1 − p): the forward multiplies these and takes one reciprocal per
// pixel, Π (1 − p) = 1 / Π (1 + exp(−d / σ)) (a product overflowing to +inf gives 0, as it
// should: Π (1 − p) is then below f32's range).
fn inv_keep(d: vec4<f32>) -> vec4<f32> {
    return 1.0 + exp(d * (-1.0 / p.sigma));
}

// Where an invocation works: mesh, tile, its pixel column x, the tile's first row, whether it
// writes (invocations past the last tile or the image's right edge work on a copy and do
// not), and its eight pixel centres (NDC-scaled) as x and two vec4 of rows.
struct Column { m: u32, t: u32, x: u32, y0: u32, live: bool, qx: vec4<f32>, qy0: vec4<f32>, qy1: vec4<f32> }

// Centres of rows y .. y + 3 (NDC-scaled).
fn rows4(y: u32) -> vec4<f32> {
    return p.scale * (vec4<f32>(f32(y)) + vec4<f32>(0.5, 1.5, 2.5, 3.5));
}

fn column(wg: vec3<u32>, l: u32) -> Column {
    let nt = p.tiles_x * p.tiles_y;
    let t = wg.x * (LANES / 8u) + l / 8u;
    let tt = min(t, nt - 1u);
    let x = (tt % p.tiles_x) * TILE + l % 8u;
    let y0 = (tt / p.tiles_x) * TILE;
    return Column(wg.z, tt, x, y0, t < nt && x < p.width, vec4<f32>(p.scale * (f32(x) + 0.5)),
                  rows4(y0), rows4(y0 + 4u));
}

@compute @workgroup_size(LANES)
fn soft_silhouette(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) l: u32) {
    let at = column(wg, l);
    let s = span(at.m, at.t);
    var inv0 = vec4<f32>(1.0);
    var inv1 = vec4<f32>(1.0);
    var n0 = vec4<u32>(0u);
    var n1 = vec4<u32>(0u);
    for (var c0 = 0u; c0 < s.n; c0 += CHUNK) {
        for (var i = c0; i < min(s.n, c0 + CHUNK); i++) {
            let t = tri(at.m, face_at(s, i));
            let a = candidate4(at.qx, at.qy0, t);
            let b = candidate4(at.qx, at.qy1, t);
            inv0 *= select(vec4<f32>(1.0), inv_keep(a.d), a.ok);
            inv1 *= select(vec4<f32>(1.0), inv_keep(b.d), b.ok);
            n0 += select(vec4<u32>(0u), vec4<u32>(1u), a.ok);
            n1 += select(vec4<u32>(0u), vec4<u32>(1u), b.ok);
        }
    }
    if (!at.live) { return; }
    for (var h = 0u; h < 2u; h++) {
        let y = at.y0 + 4u * h;
        if (y >= p.height) { break; }
        let pix = (at.m * p.height + y) * p.width + at.x;
        let n = select(n1, n0, h == 0u);
        if (any(n > vec4<u32>(p.k))) {
            // Four rows of this column to soft_select, which redoes them all.
            spill[atomicAdd(&counts[p.batch * p.tiles_x * p.tiles_y], 1u)] = pix;
            continue;
        }
        let keep = 1.0 / select(inv1, inv0, h == 0u);
        for (var r = 0u; r < 4u && y + r < p.height; r++) {
            let o = pix + r * p.width;
            alpha[o] = 1.0 - keep[r];
            state[o] = vec4<f32>(keep[r], bitcast<f32>(NONE), bitcast<f32>(NONE), 0.0);
        }
    }
}

// ---- soft_select: the k nearest candidates of four rows of a column (a spill entry) ----
// Each row's candidates gather in its own buffer of BUF entries (depth key, face, d bits, 0)
// in `entries` (per invocation; private arrays this large take LLVM minutes to compile on
// lavapipe). The k-th nearest key is found by three-way partitions of the (key, face) pairs,
// out of place between two buffers in `keys`, each pass one loop with no divergent inner loop
// (Hoare's quickselect spent most of its time there). When a buffer fills, it is cut to its k
// nearest and gathering goes on, so any number of candidates fits (k ≤ 128 < BUF).
const BUF: u32 = 256u;
@group(0) @binding(8) var<storage, read_write> entries: array<vec4<u32>>;
@group(0) @binding(9) var<storage, read_write> keys: array<vec2<u32>>;

fn key_less(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.x < b.x || (a.x == b.x && a.y < b.y);
}

// The key of rank `rank` (from 0) among the n entries from `row` (distinct keys), with the
// invocation's two key buffers from `kb`.
fn kth_key(row: u32, n: u32, rank: u32, kb: u32) -> vec2<u32> {
    for (var i = 0u; i < n; i++) {
        keys[kb + i] = entries[row + i].xy;
    }
    var src = kb;
    var dst = kb + BUF;
    var len = n;
    var r = rank;
    var kth = vec2<u32>(NONE);
    loop {
        // Pivot: the median of the first, middle and last keys.
        let a = keys[src];
        let b = keys[src + len / 2u];
        let c = keys[src + len - 1u];
        let lo = select(a, b, key_less(b, a));
        let hi = select(b, a, key_less(b, a));
        let piv = select(hi, select(c, lo, key_less(c, lo)), key_less(c, hi));
        // Keys below the pivot to the front of dst, above it to the back.
        var below = 0u;
        var above = 0u;
        for (var i = 0u; i < len; i++) {
            let k = keys[src + i];
            let less = key_less(k, piv);
            let more = key_less(piv, k);
            if (less || more) {
                keys[dst + select(len - 1u - above, below, less)] = k;
            }
            below += u32(less);
            above += u32(more);
        }
        if (r == below) {
            kth = piv;
            break;
        }
        let next = select(kb, kb + BUF, dst == kb);
        if (r < below) {
            len = below;
            src = dst;
        } else {
            r -= below + 1u;
            src = dst + len - above;
            len = above;
        }
        dst = next;
    }
    return kth;
}

// Persistent invocations walk the spill list (its length is only known on the GPU).
@compute @workgroup_size(LANES)
fn soft_select(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let nt = p.tiles_x * p.tiles_y;
    let spilled = atomicLoad(&counts[p.batch * nt]);
    let base = 4u * BUF * gid.x + vec4<u32>(0u, BUF, 2u * BUF, 3u * BUF);
    let kb = 2u * BUF * gid.x;
    for (var j = gid.x; j < spilled; j += nwg.x * LANES) {
        let pix = spill[j];
        let m = pix / (p.width * p.height);
        let x = pix % p.width;
        let y = (pix / p.width) % p.height;
        let qx = vec4<f32>(p.scale * (f32(x) + 0.5));
        let qy = rows4(y);
        let s = span(m, (y / TILE) * p.tiles_x + x / TILE);
        var n = vec4<u32>(0u);
        let rows = min(4u, p.height - y);
        for (var c0 = 0u; c0 < s.n; c0 += CHUNK) {
            let end = min(s.n, c0 + CHUNK);
            var i = c0;
            loop {
                for (; i < end && all(n < vec4<u32>(BUF)); i++) {
                    let f = face_at(s, i);
                    let c = candidate4(qx, qy, tri(m, f));
                    let key = zkey(c.z);
                    for (var r = 0u; r < 4u; r++) {
                        if (c.ok[r]) {
                            entries[base[r] + n[r]] = vec4<u32>(key[r], f, bitcast<u32>(c.d[r]), 0u);
                        }
                    }
                    n += select(vec4<u32>(0u), vec4<u32>(1u), c.ok);
                }
                if (i >= end) { break; }
                // A full buffer keeps its k nearest, in place. (`rows` is not a constant, so
                // that this loop is not unrolled into four inlined copies of kth_key.)
                for (var r = 0u; r < rows; r++) {
                    if (n[r] == BUF) {
                        let kth = kth_key(base[r], BUF, p.k - 1u, kb);
                        var kept = 0u;
                        for (var e = 0u; e < BUF; e++) {
                            let v = entries[base[r] + e];
                            if (!key_less(kth, v.xy)) {
                                entries[base[r] + kept] = v;
                                kept++;
                            }
                        }
                        n[r] = p.k;
                    }
                }
            }
        }
        for (var r = 0u; r < rows; r++) {
            var kth = vec2<u32>(NONE);
            if (n[r] > p.k) {
                kth = kth_key(base[r], n[r], p.k - 1u, kb);
            }
            // Π (1 − p) over the keys up to the k-th.
            var inv = 1.0;
            for (var e = 0u; e < n[r]; e++) {
                let v = entries[base[r] + e];
                inv *= select(1.0, inv_keep(vec4<f32>(bitcast<f32>(v.z))).x, !key_less(kth, v.xy));
            }
            let o = pix + r * p.width;
            alpha[o] = 1.0 - 1.0 / inv;
            state[o] = vec4<f32>(1.0 / inv, bitcast<vec2<f32>>(kth), 0.0);
        }
    }
}

// ---- Hard mask: per pixel the nearest face (perspective depth, ties to the lower index)
// whose projected triangle contains the pixel centre; out [B, H, W, 3] = (covered, face id
// bits or NONE, depth). Bins built with blur 0; same tiling as soft_silhouette. ----
struct Hit4 { z: vec4<f32>, f: vec4<u32> }

fn hard4(qx: vec4<f32>, qy: vec4<f32>, t: Tri, f: u32, best: Hit4) -> Hit4 {
    let w0 = ((t.c.x - t.b.x) * (qy - t.b.y) - (t.c.y - t.b.y) * (qx - t.b.x)) * t.inv_area;
    let w1 = ((t.a.x - t.c.x) * (qy - t.c.y) - (t.a.y - t.c.y) * (qx - t.c.x)) * t.inv_area;
    let w2 = 1.0 - w0 - w1;
    let zero = vec4<f32>(0.0);
    // Perspective-correct depth: 1/z interpolates linearly in screen space.
    let z = 1.0 / (w0 / t.z.x + w1 / t.z.y + w2 / t.z.z);
    let fv = vec4<u32>(f);
    let nearer = (z < best.z) | ((z == best.z) & (fv < best.f));
    let win = (w0 > zero) & (w1 > zero) & (w2 > zero) & (z > zero) & nearer & vec4<bool>(t.valid);
    return Hit4(select(best.z, z, win), select(best.f, fv, win));
}

@compute @workgroup_size(LANES)
fn hard_mask(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) l: u32) {
    let at = column(wg, l);
    let s = span(at.m, at.t);
    var h0 = Hit4(vec4<f32>(3.402823e38), vec4<u32>(NONE));
    var h1 = h0;
    for (var c0 = 0u; c0 < s.n; c0 += CHUNK) {
        for (var i = c0; i < min(s.n, c0 + CHUNK); i++) {
            let f = face_at(s, i);
            let t = tri(at.m, f);
            h0 = hard4(at.qx, at.qy0, t, f, h0);
            h1 = hard4(at.qx, at.qy1, t, f, h1);
        }
    }
    if (!at.live) { return; }
    for (var r = 0u; r < TILE; r++) {
        let y = at.y0 + r;
        if (y >= p.height) { break; }
        let z = select(h1.z[r % 4u], h0.z[r % 4u], r < 4u);
        let f = select(h1.f[r % 4u], h0.f[r % 4u], r < 4u);
        let pix = (at.m * p.height + y) * p.width + at.x;
        let covered = f != NONE;
        alpha[3u * pix] = select(0.0, 1.0, covered);
        alpha[3u * pix + 1u] = bitcast<f32>(f);
        alpha[3u * pix + 2u] = select(0.0, z, covered);
    }
}
