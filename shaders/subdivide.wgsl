// Posing a subdivided mesh from its base mesh: the dense mesh's first V vertices are the base
// vertices, then one midpoint per unique edge (a fixed linear map, so it commutes with posing).
//   out[b, i] = base[b, i]                                  for i < V
//   out[b, V + e] = (base[b, edges[e].x] + base[b, edges[e].y]) / 2

struct Params {
    batch: u32,
    base_verts: u32,
    edges: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> base: array<f32>;
@group(0) @binding(3) var<storage, read> edges: array<vec2<u32>>;

@compute @workgroup_size(64)
fn midpoints(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    let dense = p.base_verts + p.edges;
    if (i >= p.batch * dense) { return; }
    let b = i / dense;
    let v = i % dense;
    let bo = b * p.base_verts * 3u;
    for (var c = 0u; c < 3u; c++) {
        if (v < p.base_verts) {
            out[i * 3u + c] = base[bo + v * 3u + c];
        } else {
            let e = edges[v - p.base_verts];
            out[i * 3u + c] = 0.5 * (base[bo + e.x * 3u + c] + base[bo + e.y * 3u + c]);
        }
    }
}
