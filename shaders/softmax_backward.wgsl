// Backward of y = softmax(scale · x) over the last axis, from the forward's output y:
//   dx[r, :] = scale · y ⊙ (dy − Σ_c dy·y)
// One workgroup per row (GPUs) or one invocation per row (`softmax_backward_rows`, CPU
// adapters), as the forward.

struct Params {
    rows: u32,
    cols: u32,
    scale: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> dx: array<f32>;
@group(0) @binding(2) var<storage, read> y: array<f32>;
@group(0) @binding(3) var<storage, read> dy: array<f32>;

override WG: u32 = 256u;
var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(WG)
fn softmax_backward(@builtin(workgroup_id) wg: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    // `row` is uniform across the workgroup, so this early return keeps barriers uniform.
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var s = 0.0;
    for (var c = lid; c < p.cols; c += WG) { s += dy[base + c] * y[base + c]; }
    red[lid] = s;
    workgroupBarrier();
    for (var st = WG / 2u; st > 0u; st >>= 1u) {
        if (lid < st) { red[lid] = red[lid] + red[lid + st]; }
        workgroupBarrier();
    }
    let dot = red[0];
    for (var c = lid; c < p.cols; c += WG) {
        dx[base + c] = p.scale * y[base + c] * (dy[base + c] - dot);
    }
}

@compute @workgroup_size(64)
fn softmax_backward_rows(@builtin(workgroup_id) wg: vec3<u32>,
                         @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let row = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var dot = 0.0;
    for (var c = 0u; c < p.cols; c++) { dot += dy[base + c] * y[base + c]; }
    for (var c = 0u; c < p.cols; c++) {
        dx[base + c] = p.scale * y[base + c] * (dy[base + c] - dot);
    }
}
