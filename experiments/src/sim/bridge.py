"""The Python half of evovis' MuJoCo bridge: the only code that calls mujoco.

Rust drives it through pyo3. Images leave as bytes of numpy arrays (no per-pixel Python loops);
segmentation is mapped from MuJoCo's (object id, object type) pairs to scene labels with one
numpy lookup.
"""
import hashlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402


class Sim:
    def __init__(self, xml, width, height, labelled_bodies):
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width)
        # Label of every geom: the index (1-based) of the labelled body it belongs to, or of the
        # nearest labelled ancestor, so that a multi-geom object (or the robot) is one label.
        body_label = np.zeros(self.model.nbody, dtype=np.uint8)
        for label, name in enumerate(labelled_bodies, start=1):
            body_label[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)] = label
        for b in range(1, self.model.nbody):
            if body_label[b] == 0:
                body_label[b] = body_label[self.model.body_parentid[b]]
        self.geom_label = np.concatenate([body_label[self.model.geom_bodyid], [0]]).astype(np.uint8)
        mujoco.mj_forward(self.model, self.data)

    def step(self, n):
        mujoco.mj_step(self.model, self.data, nstep=n)

    def time(self):
        return float(self.data.time)

    def set_control(self, actuator, value):
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator)
        if i < 0:
            raise KeyError(f"no actuator named {actuator!r}")
        self.data.ctrl[i] = value

    def rgb(self, camera):
        self.renderer.disable_segmentation_rendering()
        self.renderer.update_scene(self.data, camera)
        return self.renderer.render().tobytes()

    def labels(self, camera):
        self.renderer.enable_segmentation_rendering()
        self.renderer.update_scene(self.data, camera)
        seg = self.renderer.render()
        self.renderer.disable_segmentation_rendering()
        ids, types = seg[..., 0], seg[..., 1]
        is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
        return np.where(is_geom, self.geom_label[np.where(is_geom, ids, -1)], 0).astype(np.uint8).tobytes()

    def body_pose(self, body):
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if i < 0:
            raise KeyError(f"no body named {body!r}")
        return list(self.data.xpos[i]) + list(self.data.xquat[i])

    def camera_pose(self, camera):
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if i < 0:
            raise KeyError(f"no camera named {camera!r}")
        return list(self.data.cam_xpos[i]) + list(self.data.cam_xmat[i]) + [float(self.model.cam_fovy[i])]

    def state_hash(self):
        h = hashlib.sha256()
        for a in (self.data.qpos, self.data.qvel, self.data.act, np.array([self.data.time])):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()

    def close(self):
        self.renderer.close()
