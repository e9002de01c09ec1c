// The precision probe (src/suite/probe.rs): one invocation per sample applies the
// operation `ops[i]` to (xs[i], ys[i]) and stores the result's bits. The inputs come
// from buffers, so no compiler can fold the operations away, and the result is stored
// as bits, so that NaN payloads and infinities come back as the device made them.

struct Params {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<storage, read> xs: array<f32>;
@group(0) @binding(1) var<storage, read> ys: array<f32>;
@group(0) @binding(2) var<storage, read> ops: array<u32>;
@group(0) @binding(3) var<storage, read_write> results: array<u32>;

var<immediate> params: Params;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if (i >= params.count) {
        return;
    }
    let x = xs[i];
    let y = ys[i];
    var r = 0.0;
    switch ops[i] {
        case 0u: { r = x + y; }
        case 1u: { r = x - y; }
        case 2u: { r = x * y; }
        case 3u: { r = x / y; }
        case 4u: { r = inverseSqrt(x); }
        case 5u: { r = exp2(x); }
        case 6u: { r = log2(x); }
        case 7u: { r = pow(x, y); }
        default: {
            // A loaded value's bits, as the model shader's finiteness tests read them.
            results[i] = bitcast<u32>(x);
            return;
        }
    }
    results[i] = bitcast<u32>(r);
}
