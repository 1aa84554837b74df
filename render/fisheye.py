"""Mitsuba sensor plugin `saga_fisheye`: the equidistant fisheye of render.camera, written in Python.

Mitsuba 3 has no fisheye sensor; this one is registered with `mi.register_sensor` (`register()`,
once per variant) and used like any sensor:

    {"type": "saga_fisheye", "fx": ..., "fy": ..., "cx": ..., "cy": ..., "max_angle_deg": 75.0,
     "far_clip": 100.0, "to_world": ..., "film": {...}, "sampler": {...}}

fx, fy, cx, cy: the camera's K in pixels of the film (OpenCV convention, (0, 0) the film's top-left
corner); max_angle_deg: the image circle's half angle. A sample at film position (u, v) (pixels,
continuous) gets the ray render.camera.unproject gives that pixel position, in Mitsuba's camera
frame (x left, y up: OpenCV's x and y negated) moved by to_world; one outside the image circle gets
weight 0 and a ray too short to hit anything, so it is black in the RGB and empty in the AOVs.
Rays start at the camera centre, as the label passes' rays do (no near clip).
"""
from __future__ import annotations

_REGISTERED: set[str] = set()
NAME = "saga_fisheye"


def register() -> None:
    """Register `saga_fisheye` with the current Mitsuba variant (idempotent)."""
    import drjit as dr
    import mitsuba as mi

    variant = mi.variant()
    if variant in _REGISTERED:
        return

    class FisheyeSensor(mi.Sensor):
        def __init__(self, props):
            mi.Sensor.__init__(self, props)
            self.fx = float(props.get("fx"))
            self.fy = float(props.get("fy"))
            self.cx = float(props.get("cx"))
            self.cy = float(props.get("cy"))
            self.max_angle_deg = float(props.get("max_angle_deg"))
            self.far_clip = float(props.get("far_clip", 1e4))
            self.m_needs_sample_3 = False
            self._opaque_to_world()

        def _opaque_to_world(self):
            # an opaque copy of to_world: a literal would be baked into the rendering kernel, and every
            # new camera pose would compile a new kernel (seconds per frame)
            self._to_world = type(self.m_to_world)(self.m_to_world)
            dr.make_opaque(self._to_world)

        def _direction(self, u, v):
            """OpenCV camera-frame direction of film position (u, v) (pixels) and whether it is imaged."""
            y = (v - self.cy) / self.fy
            x = (u - self.cx) / self.fx
            theta = dr.sqrt(x * x + y * y)
            s = dr.select(theta > 1e-12, dr.sin(theta) / dr.maximum(theta, 1e-30), 1.0)
            valid = theta <= dr.deg2rad(self.max_angle_deg)
            # Mitsuba camera frame: x left, y up
            d = mi.Vector3f(dr.select(valid, -x * s, 0.0), dr.select(valid, -y * s, 0.0),
                            dr.select(valid, dr.cos(theta), 1.0))
            return d, valid

        def _film_pixels(self, sample2):
            film = self.film()
            size = mi.ScalarVector2f(film.crop_size())
            offset = mi.ScalarVector2f(film.crop_offset())
            return sample2.x * size.x + offset.x, sample2.y * size.y + offset.y

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            u, v = self._film_pixels(sample2)
            d, valid = self._direction(u, v)
            ray = mi.Ray3f(self._to_world @ mi.Point3f(0.0, 0.0, 0.0), dr.normalize(self._to_world @ d),
                           dr.select(valid, self.far_clip, 1e-7), time, [])
            return ray, dr.select(valid, mi.Spectrum(1.0), mi.Spectrum(0.0))

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            u, v = self._film_pixels(sample2)
            d, valid = self._direction(u, v)
            dx, _ = self._direction(u + 1.0, v)
            dy, _ = self._direction(u, v + 1.0)
            o = self._to_world @ mi.Point3f(0.0, 0.0, 0.0)
            ray = mi.RayDifferential3f(mi.Ray3f(o, dr.normalize(self._to_world @ d),
                                                dr.select(valid, self.far_clip, 1e-7), time, []))
            ray.o_x = o
            ray.o_y = o
            ray.d_x = dr.normalize(self._to_world @ dx)
            ray.d_y = dr.normalize(self._to_world @ dy)
            ray.has_differentials = True
            return ray, dr.select(valid, mi.Spectrum(1.0), mi.Spectrum(0.0))

        def traverse(self, callback):
            callback.put("to_world", self.m_to_world, mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys=[]):
            self._opaque_to_world()

        def to_string(self):
            return (f"FisheyeSensor[equidistant, fx={self.fx:.3f}, fy={self.fy:.3f}, cx={self.cx:.3f}, "
                    f"cy={self.cy:.3f}, max_angle_deg={self.max_angle_deg}]")

    mi.register_sensor(NAME, lambda props: FisheyeSensor(props))
    _REGISTERED.add(variant)


def sensor_params(K, lens) -> dict:
    """`saga_fisheye` fields reproducing K (pixels of the rendered film) and a fisheye render.camera.Lens."""
    if abs(float(K[0][1])) > 1e-9:
        raise ValueError("camera intrinsics have a skew term; the fisheye sensor cannot represent it")
    return {"type": NAME, "fx": float(K[0][0]), "fy": float(K[1][1]), "cx": float(K[0][2]), "cy": float(K[1][2]),
            "max_angle_deg": float(lens.max_angle_deg)}
