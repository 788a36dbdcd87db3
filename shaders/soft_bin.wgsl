// Screen-tile binning of the faces of B meshes that share one face list (after
// soft_common.wgsl), so that per-pixel work scales with the faces near a pixel, not with F.
// One run: soft_bin_clear zeroes the counters; soft_bin_count projects every face once (the
// records) and counts, with integer atomics, the tiles its candidate box touches; soft_bin_scan
// turns counts into list offsets, one workgroup per mesh; soft_bin_fill writes each face into
// its tiles' lists; soft_bin_sort puts each list in ascending face order (the fill's atomic
// cursors leave it to the scheduler), so every run walks the lists, and multiplies per-face
// factors along them, in the same order: results are bit-identical run to run. A tile whose
// list would end past `capacity` is marked NONE and searched over all faces (in face order)
// instead, as is a list soft_bin_sort cannot finish: lists never drop a face.
//
// Layouts (T = tiles_x · tiles_y, tile (tx, ty) at ty · tiles_x + tx, all u32 bits):
// counts [B·T + 1] — the last word counts the pixels with more than k candidates (soft.wgsl);
// offsets [B·T]; lists [B, capacity].

@group(0) @binding(1) var<storage, read_write> recs_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> offsets: array<u32>;
@group(0) @binding(5) var<storage, read_write> lists: array<u32>;
@group(0) @binding(6) var<storage, read> verts: array<f32>;
@group(0) @binding(7) var<storage, read> faces: array<u32>;

// Grid folded as kernels::grid does: (x, y) workgroups of 64.
@compute @workgroup_size(64)
fn soft_bin_clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.y * nwg.x * 64u + gid.x;
    if (i <= p.batch * p.tiles_x * p.tiles_y) {
        atomicStore(&counts[i], 0u);
    }
}

// Tiles (tx0, ty0, tx1, ty1), inclusive, under a pixel box; empty when tx0 > tx1.
fn tile_range(b: vec4<i32>) -> vec4<i32> {
    if (b.x > b.z || b.y > b.w) { return vec4<i32>(1, 1, 0, 0); }
    return b / i32(TILE);
}

fn vertex(m: u32, i: u32) -> vec3<f32> {
    let o = 3u * (m * p.verts + i);
    return vec3<f32>(verts[o], verts[o + 1u], verts[o + 2u]);
}

// One invocation per (face, mesh): grid (⌈F / 64⌉, 1, B).
@compute @workgroup_size(64)
fn soft_bin_count(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = gid.x;
    let m = gid.z;
    if (f >= p.faces) { return; }
    let a = project(vertex(m, faces[3u * f]));
    let b = project(vertex(m, faces[3u * f + 1u]));
    let c = project(vertex(m, faces[3u * f + 2u]));
    let o = (m * p.faces + f) * REC;
    recs_out[o] = a.x;
    recs_out[o + 1u] = a.y;
    recs_out[o + 2u] = b.x;
    recs_out[o + 3u] = b.y;
    recs_out[o + 4u] = c.x;
    recs_out[o + 5u] = c.y;
    recs_out[o + 6u] = a.z;
    recs_out[o + 7u] = b.z;
    recs_out[o + 8u] = c.z;
    let r = tile_range(pixel_box(make_tri(a.xy, b.xy, c.xy, vec3<f32>(a.z, b.z, c.z))));
    recs_out[o + 9u] = bitcast<f32>(u32(r.x) | (u32(r.z) << 16u));
    recs_out[o + 10u] = bitcast<f32>(u32(r.y) | (u32(r.w) << 16u));
    recs_out[o + 11u] = 0.0;
    let base = m * p.tiles_x * p.tiles_y;
    for (var ty = r.y; ty <= r.w; ty++) {
        for (var tx = r.x; tx <= r.z; tx++) {
            atomicAdd(&counts[base + u32(ty) * p.tiles_x + u32(tx)], 1u);
        }
    }
}

// Exclusive prefix sum of one mesh's tile counts (workgroup m): each invocation scans a
// contiguous run of tiles. Zeroes the counts again for soft_bin_fill's cursors.
var<workgroup> run_sums: array<u32, 64>;

@compute @workgroup_size(64)
fn soft_bin_scan(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) l: u32) {
    let nt = p.tiles_x * p.tiles_y;
    let base = wg.x * nt;
    let run = (nt + 63u) / 64u;
    let t0 = min(l * run, nt);
    let t1 = min(t0 + run, nt);
    var s = 0u;
    for (var t = t0; t < t1; t++) {
        s += atomicLoad(&counts[base + t]);
    }
    run_sums[l] = s;
    workgroupBarrier();
    var at = 0u;
    for (var j = 0u; j < l; j++) {
        at += run_sums[j];
    }
    for (var t = t0; t < t1; t++) {
        let c = atomicLoad(&counts[base + t]);
        // Every tile from the first that does not fit on is searched over all faces.
        offsets[base + t] = select(at, NONE, at + c > p.capacity);
        atomicStore(&counts[base + t], 0u);
        at += c;
    }
}

// One invocation per (face, mesh), as soft_bin_count, over the tile range in its record; the
// counts end as they were counted (0 for tiles marked NONE).
@compute @workgroup_size(64)
fn soft_bin_fill(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = gid.x;
    let m = gid.z;
    if (f >= p.faces) { return; }
    let r2 = recs[(m * p.faces + f) * (REC / 4u) + 2u];
    let cols = bitcast<u32>(r2.y);
    let rows = bitcast<u32>(r2.z);
    let base = m * p.tiles_x * p.tiles_y;
    for (var ty = rows & 0xffffu; ty <= rows >> 16u; ty++) {
        for (var tx = cols & 0xffffu; tx <= cols >> 16u; tx++) {
            let t = base + ty * p.tiles_x + tx;
            let o = offsets[t];
            if (o != NONE) {
                lists[m * p.capacity + o + atomicAdd(&counts[t], 1u)] = f;
            }
        }
    }
}

// One invocation per (tile, mesh): grid folded as kernels::grid does over tiles_x · tiles_y
// tiles, z = mesh. Insertion sort in place: the fill's atomics leave each list nearly in face
// order (faces are filled in index order, give or take what ran at once), so the cost is the
// length plus the few inversions. The sort moves entries by shifting, so the list stays a
// permutation of its faces at every step; an invocation that would pass SORT_BUDGET steps
// (llvmpipe ends any loop nest silently at 65535 iterations) stops and marks its tile NONE,
// to be searched over all faces in face order, which gives the same products bit for bit: a
// face outside the list is no candidate of the tile's pixels and multiplies by exactly 1.
override SORT_BUDGET: u32 = 60000u;

@compute @workgroup_size(64)
fn soft_bin_sort(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let nt = p.tiles_x * p.tiles_y;
    let t = gid.y * nwg.x * 64u + gid.x;
    if (t >= nt) { return; }
    let i = gid.z * nt + t;
    let o = offsets[i];
    if (o == NONE) { return; }
    let n = atomicLoad(&counts[i]);
    let base = gid.z * p.capacity + o;
    var steps = 0u;
    var k = 1u;
    for (; k < n && steps < SORT_BUDGET; k++) {
        let f = lists[base + k];
        var j = k;
        steps += 1u;
        for (; j > 0u && steps < SORT_BUDGET; j--) {
            let prev = lists[base + j - 1u];
            if (prev <= f) { break; }
            lists[base + j] = prev;
            steps += 1u;
        }
        lists[base + j] = f;
    }
    if (k < n || steps >= SORT_BUDGET) {
        offsets[i] = NONE;
        atomicStore(&counts[i], 0u);
    }
}
