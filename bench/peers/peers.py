"""The peers of `illum bench --peers`: illum's default model written the way a user
of each would write it (WGSL through wgpu, a Taichi kernel on its CPU backend, numpy
float32), each shading the inputs that illum wrote.

A case directory holds `scene.json` (see `load_case`) and the G-buffer's
`normals.f32`, `positions.f32` and `albedo.f32`: little-endian float32, three per
pixel, row 0 at the top. A peer writes its image beside them as
`radiance.PEER.f32`, in the same layout, for illum to check against its f64
reference.
"""

import json
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


class Case:
    def __init__(self, path):
        with open(os.path.join(path, "scene.json")) as f:
            s = json.load(f)
        self.path = path
        self.width, self.height = s["width"], s["height"]
        self.pixels = self.width * self.height
        self.eye = np.array(s["eye"], np.float32)
        self.ambient = np.array(s["ambient"], np.float32)
        self.kd = np.array(s["kd"], np.float32)
        self.ks = np.array(s["ks"], np.float32)
        self.emission = np.array(s["emission"], np.float32)
        self.shininess = np.float32(s["shininess"])
        self.blinn = s["specular"] == "blinn"
        lights = s["lights"]
        self.light_point = np.array([l["point"] for l in lights], bool)
        self.light_vector = np.array([l["vector"] for l in lights], np.float32).reshape(-1, 3)
        self.light_diffuse = np.array([l["diffuse"] for l in lights], np.float32).reshape(-1, 3)
        self.light_specular = np.array([l["specular"] for l in lights], np.float32).reshape(-1, 3)

        def channel(name):
            a = np.fromfile(os.path.join(path, name + ".f32"), dtype="<f4")
            if a.size != 3 * self.pixels:
                raise ValueError(f"{path}/{name}.f32: {a.size} floats, expected {3 * self.pixels}")
            return a.reshape(self.pixels, 3)

        self.normals = channel("normals")
        self.positions = channel("positions")
        self.albedo = channel("albedo")

    def write(self, peer, image):
        image.astype("<f4").tofile(os.path.join(self.path, f"radiance.{peer}.f32"))


class NumpyPeer:
    """Vectorised float32 numpy, over blocks of pixels that stay in cache."""

    BLOCK = 1 << 15

    def __init__(self, case):
        self.case = case
        self.out = np.zeros((case.pixels, 3), np.float32)

    def run(self):
        c = self.case
        f32 = np.float32
        for s in range(0, c.pixels, self.BLOCK):
            e_ = min(s + self.BLOCK, c.pixels)
            n = c.normals[s:e_]
            background = ~np.any(n != 0, axis=1)
            length = np.sqrt(np.einsum("ij,ij->i", n, n))
            length[background] = 1
            n = n / length[:, None]
            p = c.positions[s:e_]
            e = c.eye - p
            e /= np.sqrt(np.einsum("ij,ij->i", e, e))[:, None]
            r = f32(2) * np.einsum("ij,ij->i", e, n)[:, None] * n - e
            diffuse = np.zeros_like(n)
            specular = np.zeros_like(n)
            for k in range(len(c.light_point)):
                if c.light_point[k]:
                    l = c.light_vector[k] - p
                    l /= np.sqrt(np.einsum("ij,ij->i", l, l))[:, None]
                else:
                    l = c.light_vector[k]
                ndl = n @ l if l.ndim == 1 else np.einsum("ij,ij->i", n, l)
                lit = ndl > 0
                if c.blinn:
                    h = e + l
                    h /= np.sqrt(np.einsum("ij,ij->i", h, h))[:, None]
                    cos = np.einsum("ij,ij->i", n, h)
                else:
                    cos = r @ l if l.ndim == 1 else np.einsum("ij,ij->i", r, l)
                np.maximum(cos, f32(0), out=cos)
                diffuse += np.where(lit, ndl, f32(0))[:, None] * c.light_diffuse[k]
                specular += np.where(lit, cos**c.shininess, f32(0))[:, None] * c.light_specular[k]
            color = c.emission + c.kd * c.albedo[s:e_] * (c.ambient + diffuse) + c.ks * specular
            color[background] = 0
            self.out[s:e_] = color

    def image(self):
        return self.out


class TaichiPeer:
    """A Taichi kernel on its CPU backend, over the numpy arrays in place."""

    def __init__(self, case):
        import taichi as ti

        if not getattr(TaichiPeer, "_kernel", None):
            ti.init(arch=ti.cpu, default_fp=ti.f32, offline_cache=True, log_level=ti.WARN)
            TaichiPeer._kernel = self._build(ti)
            TaichiPeer._ti = ti
        self.case = case
        self.out = np.zeros((case.pixels, 3), np.float32)
        self.params = np.concatenate(
            [case.eye, case.ambient, case.kd, case.ks, case.emission, [case.shininess]]
        ).astype(np.float32)
        self.lights = np.concatenate(
            [
                case.light_vector,
                case.light_point.astype(np.float32)[:, None],
                case.light_diffuse,
                case.light_specular,
            ],
            axis=1,
        ).astype(np.float32)

    @staticmethod
    def _build(ti):
        vec3 = ti.math.vec3

        @ti.kernel
        def shade(
            normals: ti.types.ndarray(dtype=vec3, ndim=1),
            positions: ti.types.ndarray(dtype=vec3, ndim=1),
            albedo: ti.types.ndarray(dtype=vec3, ndim=1),
            lights: ti.types.ndarray(dtype=ti.f32, ndim=2),
            params: ti.types.ndarray(dtype=ti.f32, ndim=1),
            blinn: ti.i32,
            out: ti.types.ndarray(dtype=vec3, ndim=1),
        ):
            eye = vec3(params[0], params[1], params[2])
            ambient = vec3(params[3], params[4], params[5])
            kd = vec3(params[6], params[7], params[8])
            ks = vec3(params[9], params[10], params[11])
            emission = vec3(params[12], params[13], params[14])
            shininess = params[15]
            for i in range(normals.shape[0]):
                n_in = normals[i]
                color = vec3(0.0)
                if n_in.x != 0 or n_in.y != 0 or n_in.z != 0:
                    n = n_in.normalized()
                    p = positions[i]
                    e = (eye - p).normalized()
                    r = 2.0 * e.dot(n) * n - e
                    diffuse = vec3(0.0)
                    specular = vec3(0.0)
                    for k in range(lights.shape[0]):
                        v = vec3(lights[k, 0], lights[k, 1], lights[k, 2])
                        l = v
                        if lights[k, 3] != 0:
                            l = (v - p).normalized()
                        ndl = n.dot(l)
                        if ndl > 0:
                            diffuse += ndl * vec3(lights[k, 4], lights[k, 5], lights[k, 6])
                            s = 0.0
                            if blinn != 0:
                                s = ti.max(n.dot((e + l).normalized()), 0.0)
                            else:
                                s = ti.max(r.dot(l), 0.0)
                            specular += ti.pow(s, shininess) * vec3(
                                lights[k, 7], lights[k, 8], lights[k, 9]
                            )
                    color = emission + kd * albedo[i] * (ambient + diffuse) + ks * specular
                out[i] = color

        return shade

    def run(self):
        c = self.case
        TaichiPeer._kernel(
            c.normals, c.positions, c.albedo, self.lights, self.params, int(c.blinn), self.out
        )
        TaichiPeer._ti.sync()

    def image(self):
        return self.out


class WgpuPeer:
    """`shade.wgsl` through wgpu, on the adapter wgpu picks (lavapipe here)."""

    def __init__(self, case):
        import wgpu

        if not getattr(WgpuPeer, "_device", None):
            adapter = wgpu.gpu.request_adapter_sync(power_preference="high-performance")
            WgpuPeer._adapter = adapter
            WgpuPeer._device = adapter.request_device_sync(
                required_limits={
                    "max-storage-buffer-binding-size": adapter.limits["max-storage-buffer-binding-size"],
                    "max-buffer-size": adapter.limits["max-buffer-size"],
                }
            )
            with open(os.path.join(HERE, "shade.wgsl")) as f:
                module = WgpuPeer._device.create_shader_module(code=f.read())
            WgpuPeer._pipeline = WgpuPeer._device.create_compute_pipeline(
                layout="auto", compute={"module": module, "entry_point": "main"}
            )
        self.device = WgpuPeer._device
        self.case = case
        d, usage = self.device, wgpu.BufferUsage
        params = np.zeros(24, np.float32)
        for k, v in enumerate([case.eye, case.ambient, case.kd, case.ks, case.emission]):
            params[4 * k : 4 * k + 3] = v
        params.view(np.uint32)[20:23] = [case.pixels, len(case.light_point), int(case.blinn)]
        params[23] = case.shininess
        lights = np.zeros((max(len(case.light_point), 1), 12), np.float32)
        lights[: len(case.light_point), 0:3] = case.light_vector
        lights[: len(case.light_point), 3] = case.light_point
        lights[: len(case.light_point), 4:7] = case.light_diffuse
        lights[: len(case.light_point), 8:11] = case.light_specular
        storage = usage.STORAGE | usage.COPY_DST
        buffers = [
            d.create_buffer_with_data(data=params, usage=usage.UNIFORM),
            d.create_buffer_with_data(data=lights, usage=storage),
            d.create_buffer_with_data(data=case.normals, usage=storage),
            d.create_buffer_with_data(data=case.positions, usage=storage),
            d.create_buffer_with_data(data=case.albedo, usage=storage),
        ]
        self.radiance = d.create_buffer(size=case.pixels * 12, usage=usage.STORAGE | usage.COPY_SRC)
        buffers.append(self.radiance)
        self.bind_group = d.create_bind_group(
            layout=WgpuPeer._pipeline.get_bind_group_layout(0),
            entries=[
                {"binding": k, "resource": {"buffer": b, "offset": 0, "size": b.size}}
                for k, b in enumerate(buffers)
            ],
        )
        self.buffers = buffers

    def run(self):
        encoder = self.device.create_command_encoder()
        compute = encoder.begin_compute_pass()
        compute.set_pipeline(WgpuPeer._pipeline)
        compute.set_bind_group(0, self.bind_group)
        compute.dispatch_workgroups((self.case.pixels + 63) // 64)
        compute.end()
        self.device.queue.submit([encoder.finish()])
        # Reading 16 bytes back waits for the dispatch (on_submitted_work_done_sync
        # fails in this wgpu release); the copy is negligible next to the shading.
        self.device.queue.read_buffer(self.radiance, 0, 16)

    def image(self):
        data = self.device.queue.read_buffer(self.radiance)
        return np.frombuffer(data, np.float32).reshape(-1, 3)


PEERS = {"wgpu": WgpuPeer, "taichi": TaichiPeer, "numpy": NumpyPeer}


def timed(fn):
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1e3
