#!/usr/bin/env python3
"""What 1080p passes of the shape of illum's 1-light frame cost through wgpu, on the
adapter wgpu picks (lavapipe on a machine without a GPU): three RGBA32F channels read,
one written, with the model, without it, and through three kinds of output
(BENCHMARKS.md, *The 1-light frame: one submission against thirty-two*).

    target/peers-venv/bin/python bench/wgpu_passes.py [REPEATS]

Each pass reads the normal, position and albedo of every pixel from sampled textures
and writes one RGBA32F value per pixel:
- model -> storage buffer: the 1-light Phong model, into a storage buffer;
- model -> storage texture: the same, into a storage texture;
- model -> colour attachment: the same, from a fragment shader over a full-screen
  triangle;
- reads only -> storage buffer: the three reads summed, no model;
- constant -> storage buffer: no reads, a value from the invocation id.

The passes run in turn, REPEATS rounds (default 7); each time is one submission and a
16-byte readback that waits for it. Prints the median and the fastest of each.
"""

import statistics
import sys
import time

import numpy as np
import wgpu

W, H = 1920, 1080

MODEL = """
fn shade(n_in: vec3<f32>, p: vec3<f32>, c: vec3<f32>) -> vec4<f32> {
    let n = normalize(n_in);
    let e = normalize(vec3<f32>(0.0, 0.0, 10.0) - p);
    let r = 2.0 * dot(e, n) * n - e;
    let l = normalize(vec3<f32>(3.0, 4.0, 5.0) - p);
    let ndl = dot(n, l);
    var d = 0.0;
    var s = 0.0;
    if (ndl > 0.0) {
        d = ndl;
        s = pow(max(dot(r, l), 0.0), 32.0);
    }
    return vec4<f32>(c * (0.1 + d) + vec3<f32>(s), 1.0);
}
"""

READS_ONLY = """
fn shade(n_in: vec3<f32>, p: vec3<f32>, c: vec3<f32>) -> vec4<f32> {
    return vec4<f32>(n_in + p + c, 1.0);
}
"""

INPUTS = """
@group(0) @binding(0) var tn: texture_2d<f32>;
@group(0) @binding(1) var tp: texture_2d<f32>;
@group(0) @binding(2) var ta: texture_2d<f32>;
fn pixel(q: vec2<i32>) -> vec4<f32> {
    return shade(textureLoad(tn, q, 0).xyz, textureLoad(tp, q, 0).xyz, textureLoad(ta, q, 0).xyz);
}
"""

TO_BUFFER = """
@group(0) @binding(3) var<storage, read_write> o: array<vec4<f32>>;
@compute @workgroup_size(8, 8)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= 1920u || g.y >= 1080u) { return; }
    let q = vec2<i32>(g.xy);
    o[q.y * 1920 + q.x] = pixel(q);
}
"""

TO_TEXTURE = """
@group(0) @binding(3) var o: texture_storage_2d<rgba32float, write>;
@compute @workgroup_size(8, 8)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= 1920u || g.y >= 1080u) { return; }
    let q = vec2<i32>(g.xy);
    textureStore(o, q, pixel(q));
}
"""

TO_ATTACHMENT = """
@vertex
fn vs(@builtin(vertex_index) v: u32) -> @builtin(position) vec4<f32> {
    let x = f32((v << 1u) & 2u) * 2.0 - 1.0;
    let y = f32(v & 2u) * 2.0 - 1.0;
    return vec4<f32>(x, y, 0.0, 1.0);
}
@fragment
fn fs(@builtin(position) f: vec4<f32>) -> @location(0) vec4<f32> {
    return pixel(vec2<i32>(f.xy));
}
"""

CONSTANT = """
@group(0) @binding(3) var<storage, read_write> o: array<vec4<f32>>;
@compute @workgroup_size(8, 8)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= 1920u || g.y >= 1080u) { return; }
    o[g.y * 1920u + g.x] = vec4<f32>(f32(g.x), f32(g.y), 0.0, 1.0);
}
"""


def main():
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    adapter = wgpu.gpu.request_adapter_sync(power_preference="high-performance")
    print(f"adapter: {adapter.info['device']}", file=sys.stderr)
    device = adapter.request_device_sync(
        required_limits={"max_buffer_size": 1 << 30, "max_storage_buffer_binding_size": 1 << 27}
    )
    tu, bu = wgpu.TextureUsage, wgpu.BufferUsage
    rng = np.random.default_rng(1)

    def channel(scale):
        a = (rng.standard_normal((H, W, 4)) * scale).astype(np.float32)
        a[..., 3] = 1.0
        t = device.create_texture(size=(W, H, 1), format="rgba32float", usage=tu.TEXTURE_BINDING | tu.COPY_DST)
        device.queue.write_texture(
            {"texture": t}, a.tobytes(), {"bytes_per_row": W * 16, "rows_per_image": H}, (W, H, 1)
        )
        return t

    inputs = [channel(1.0), channel(5.0), channel(1.0)]
    out_buffer = device.create_buffer(size=W * H * 16, usage=bu.STORAGE | bu.COPY_SRC)
    out_texture = device.create_texture(
        size=(W, H, 1), format="rgba32float", usage=tu.STORAGE_BINDING | tu.RENDER_ATTACHMENT
    )
    probe = device.create_buffer(size=16, usage=bu.MAP_READ | bu.COPY_DST)

    def entries(out, with_inputs=True):
        e = [{"binding": i, "resource": t.create_view()} for i, t in enumerate(inputs)] if with_inputs else []
        if out is out_buffer:
            e.append({"binding": 3, "resource": {"buffer": out_buffer, "offset": 0, "size": out_buffer.size}})
        elif out is out_texture:
            e.append({"binding": 3, "resource": out_texture.create_view()})
        return e

    def compute(code, out, with_inputs=True):
        module = device.create_shader_module(code=code)
        pipeline = device.create_compute_pipeline(layout="auto", compute={"module": module, "entry_point": "main"})
        group = device.create_bind_group(layout=pipeline.get_bind_group_layout(0), entries=entries(out, with_inputs))

        def run(encoder):
            p = encoder.begin_compute_pass()
            p.set_pipeline(pipeline)
            p.set_bind_group(0, group)
            p.dispatch_workgroups(W // 8, H // 8)
            p.end()

        return run

    def fragment(code):
        module = device.create_shader_module(code=code)
        pipeline = device.create_render_pipeline(
            layout="auto",
            vertex={"module": module, "entry_point": "vs"},
            fragment={"module": module, "entry_point": "fs", "targets": [{"format": "rgba32float"}]},
            primitive={"topology": "triangle-list"},
        )
        group = device.create_bind_group(layout=pipeline.get_bind_group_layout(0), entries=entries(None))
        view = out_texture.create_view()

        def run(encoder):
            p = encoder.begin_render_pass(
                color_attachments=[{"view": view, "load_op": "clear", "store_op": "store", "clear_value": (0, 0, 0, 0)}]
            )
            p.set_pipeline(pipeline)
            p.set_bind_group(0, group)
            p.draw(3)
            p.end()

        return run

    passes = {
        "model -> storage buffer": compute(MODEL + INPUTS + TO_BUFFER, out_buffer),
        "model -> storage texture": compute(MODEL + INPUTS + TO_TEXTURE, out_texture),
        "model -> colour attachment": fragment(MODEL + INPUTS + TO_ATTACHMENT),
        "reads only -> storage buffer": compute(READS_ONLY + INPUTS + TO_BUFFER, out_buffer),
        "constant -> storage buffer": compute(CONSTANT, out_buffer, with_inputs=False),
    }

    def timed(run):
        start = time.perf_counter()
        encoder = device.create_command_encoder()
        run(encoder)
        # The readback waits for the pass: one submission, then a 16-byte map.
        encoder.copy_buffer_to_buffer(out_buffer, 0, probe, 0, 16)
        device.queue.submit([encoder.finish()])
        probe.map_sync(wgpu.MapMode.READ)
        probe.unmap()
        return (time.perf_counter() - start) * 1e3

    for run in passes.values():
        timed(run)  # warm-up: the driver compiles on first use
    times = {name: [] for name in passes}
    for _ in range(repeats):
        for name, run in passes.items():
            times[name].append(timed(run))
    for name, t in times.items():
        print(f"{name:30s} median {statistics.median(t):7.1f} ms   fastest {min(t):7.1f} ms")


if __name__ == "__main__":
    main()
