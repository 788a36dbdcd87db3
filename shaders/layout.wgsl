// Data movement the models need.
//   copy2d:    out[o_off + z·o_bs + r·o_rs + c] = src[s_off + z·s_bs + r·s_rs + c]
//              for z < batch, r < rows, c < cols — slices, concatenation (copy each part into
//              its place), prepending tokens, splitting packed projections.
//   transpose: out[z, c, r] = src[z, r, c] for src [batch, rows, cols].

struct Params {
    batch: u32, rows: u32, cols: u32, s_off: u32,
    s_bs: u32, s_rs: u32, o_off: u32, o_bs: u32,
    o_rs: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;

// Grid: x over columns in 64s, y over rows (folded with x when rows > 65535 is not needed:
// callers keep rows per dispatch within the limit), z over the batch.
@compute @workgroup_size(64)
fn copy2d(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    let z = gid.z;
    if (c >= p.cols || r >= p.rows || z >= p.batch) { return; }
    out[p.o_off + z * p.o_bs + r * p.o_rs + c] = src[p.s_off + z * p.s_bs + r * p.s_rs + c];
}

var<workgroup> tile: array<array<f32, 17>, 16>;

// 16×16 tiles through workgroup memory so both the read and the write walk memory in order.
@compute @workgroup_size(16, 16)
fn transpose(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) l: vec3<u32>) {
    let z = wg.z;
    let r = wg.y * 16u + l.y;
    let c = wg.x * 16u + l.x;
    let plane = p.rows * p.cols;
    if (r < p.rows && c < p.cols) {
        tile[l.y][l.x] = src[z * plane + r * p.cols + c];
    }
    workgroupBarrier();
    let orow = wg.x * 16u + l.y;   // output row = input column
    let ocol = wg.y * 16u + l.x;   // output column = input row
    if (orow < p.cols && ocol < p.rows) {
        out[z * plane + orow * p.rows + ocol] = tile[l.x][l.y];
    }
}
