"""The Python half of evovis' MuJoCo bridge: the only code that calls mujoco.

Rust drives it through pyo3. Images leave as bytes of numpy arrays (no per-pixel Python loops);
segmentation is mapped from MuJoCo's (object id, object type) pairs to scene labels with one
numpy lookup.
"""
import copy
import hashlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import _render, gl_context  # noqa: E402


ARM_JOINTS = [f"arm/joint{i}" for i in range(1, 8)]
GRIP_SITE = "arm/hand/grip_site"
HAND = "arm/hand/right_gripper"
LEFT_FINGER = ("arm/hand/leftfinger", "arm/hand/finger_joint1_tip")
RIGHT_FINGER = ("arm/hand/rightfinger", "arm/hand/finger_joint2_tip")
# The hand's touch sensors, in the order `Sim.touch` reports them.
TOUCH_SITES = ["arm/hand/touch_leftfinger", "arm/hand/touch_rightfinger", "arm/hand/touch_palm"]


def robosuite_assets():
    """Where `pip install --no-deps robosuite` put its models, found without importing it."""
    import importlib.util

    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("No module named 'robosuite' (the robot models)")
    return os.path.join(list(spec.submodule_search_locations)[0], "models", "assets")


def attach_meshes(scene):
    """Each `mesh:NAME:MODEL` frame of the scene gets robosuite's household object MODEL (its
    textured mesh) attached, so the object body around the frame carries it."""
    frames = [f for f in scene.frames if (f.name or "").startswith("mesh:")]
    if not frames:
        return
    assets = robosuite_assets()
    for frame in frames:
        _, name, model = frame.name.split(":")
        obj = mujoco.MjSpec.from_file(os.path.join(assets, "objects", f"{model}.xml"))
        frame.attach_body(obj.body("object"), f"object:{name}/", "")


def compose_panda(scene, home):
    """The scene with robosuite's Franka Panda and its gripper attached at the `arm_mount`
    frame, composed with MjSpec. The arm's torque motors are replaced by joint position servos
    and its bodies are gravity-compensated, so that inverse kinematics can command joint targets."""
    assets = robosuite_assets()
    arm = mujoco.MjSpec.from_file(os.path.join(assets, "robots", "panda", "robot.xml"))
    hand = mujoco.MjSpec.from_file(os.path.join(assets, "grippers", "panda_gripper.xml"))
    for actuator in list(arm.actuators):
        arm.delete(actuator)
    for i in range(1, 8):
        kp, kv = 800.0, 80.0
        arm.add_actuator(name=f"joint{i}", target=f"joint{i}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                         gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                         gainprm=[kp] + [0] * 9, biasprm=[0, -kp, -kv] + [0] * 7,
                         ctrlrange=[-3.1, 3.1], ctrllimited=True)
    for body in arm.bodies:
        body.gravcomp = 1.0
    for body in hand.bodies:
        body.gravcomp = 1.0
    # robosuite's visualisation sites (a 10 m long line among them) would show in the eyes.
    for site in hand.sites:
        site.rgba = [0, 0, 0, 0]
    # Touch sensors where Schiebener et al.'s hand had them: the end of each finger (the last
    # 4 mm of the finger's mesh, not its inner pad) and the palm between the fingers (the
    # bottom of the hand's collision hull). A touch sensor sums the normal forces of its body's
    # contacts that fall inside its site.
    box = mujoco.mjtGeom.mjGEOM_BOX
    for finger, side in (("leftfinger", 1.0), ("rightfinger", -1.0)):
        hand.body(finger).add_site(name=f"touch_{finger}", type=box, pos=[0, side * 0.007, 0.0535],
                                   size=[0.011, 0.010, 0.004], rgba=[0, 0, 0, 0])
    hand.body("right_gripper").add_site(name="touch_palm", type=box, pos=[0, 0, 0.066],
                                        size=[0.035, 0.025, 0.005], rgba=[0, 0, 0, 0])
    arm.body("right_hand").add_frame().attach_body(hand.body("right_gripper"), "hand/", "")
    scene.frame("arm_mount").attach_body(arm.body("base"), "arm/", "")
    for name in TOUCH_SITES:
        scene.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_TOUCH,
                         objtype=mujoco.mjtObj.mjOBJ_SITE, objname=name)
    # The robot's own links do not collide with each other (the inverse kinematics keeps the
    # posture natural; robosuite relies on its controllers for that), only with the world.
    robot = [b.name for b in scene.bodies if b.name.startswith("arm/")]
    for i, a in enumerate(robot):
        for b in robot[i + 1:]:
            scene.add_exclude(bodyname1=a, bodyname2=b)
    # Grasping, as MuJoCo's known pitfalls advise: elliptic friction cones with a raised
    # impratio (the fingertips' pads are boxes already), and per object a weld to the hand,
    # inactive until both fingers touch it (`Sim.grasp`), which makes a grasp firm.
    scene.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    scene.option.impratio = 10.0
    for body in scene.bodies:
        if body.name.startswith("object:"):
            scene.add_equality(name=f"grasp:{body.name}", type=mujoco.mjtEq.mjEQ_WELD,
                               objtype=mujoco.mjtObj.mjOBJ_BODY, name1=HAND, name2=body.name,
                               active=False)
    model = scene.compile()
    for i, q in zip(range(7), home):
        model.qpos0[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, ARM_JOINTS[i])]] = q
    return model


def render_rgb(renderer, data, camera):
    renderer.disable_segmentation_rendering()
    renderer.update_scene(data, camera)
    return renderer.render().tobytes()


def render_depth(renderer, data, camera):
    # Distance along the camera's viewing axis, in metres, per pixel (float32, row-major):
    # what a depth camera beside the eye would measure.
    renderer.enable_depth_rendering()
    renderer.update_scene(data, camera)
    d = renderer.render()
    renderer.disable_depth_rendering()
    return np.ascontiguousarray(d, dtype=np.float32).tobytes()


def render_labels(renderer, data, camera, geom_label):
    renderer.enable_segmentation_rendering()
    renderer.update_scene(data, camera)
    seg = renderer.render()
    renderer.disable_segmentation_rendering()
    ids, types = seg[..., 0], seg[..., 1]
    is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
    return np.where(is_geom, geom_label[np.where(is_geom, ids, -1)], 0).astype(np.uint8).tobytes()


def render_quick_rgb(renderer, data, camera):
    # Colour without shadows or reflections: the software renderer spends most of a frame
    # on the lights' shadow maps, and a film of the robot watching itself needs
    # where things are, not how they are lit.
    renderer.disable_segmentation_rendering()
    renderer.update_scene(data, camera)
    flags = renderer.scene.flags
    off = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION)
    saved = [flags[f] for f in off]
    for f in off:
        flags[f] = 0
    try:
        return renderer.render().tobytes()
    finally:
        for f, v in zip(off, saved):
            flags[f] = v


def render_all(renderer, data, camera, geom_label):
    return (render_rgb(renderer, data, camera), render_depth(renderer, data, camera),
            render_labels(renderer, data, camera, geom_label))


class RenderThread:
    """A thread that keeps one GL context for the life of the process, on which simulators'
    renderers are made and draw (a GL context is current on one thread only, hence the thread).
    Mesa's software renderer compiles its shaders again for every new context: a renderer with
    a context of its own cost 0.17 s to make and 0.12 s more on its first frame, one on a kept
    context 0.04 s and nothing more, and a job makes a simulator per placement it renders."""

    # The context's own framebuffer is never drawn to (renderers draw into MuJoCo's offscreen
    # buffer, sized by the model), so its size is the same for every scene.
    SIZE = (640, 480)

    def __init__(self, name):
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self.context = None

    def submit(self, f, *args):
        def run():
            if self.context is None:
                self.context = gl_context.GLContext(*self.SIZE)
                self.context.make_current()
            return f(*args)
        return self.pool.submit(run)

    def call(self, f, *args):
        return self.submit(f, *args).result()


_render_threads = []
_render_threads_lock = threading.Lock()


def render_threads():
    """The process's two render threads, made at the first call: a simulator's first eye
    renders on the first, its second eye at the same time on the second. The software
    renderer's own threads do not halve a frame's time (139 ms of wall time for 270 ms of
    CPU); two frames at once on two contexts took 193 ms where one after the other took 287,
    and the images are the same whichever context made them."""
    with _render_threads_lock:
        if not _render_threads:
            _render_threads.extend([RenderThread("evovis-render"), RenderThread("evovis-render-2")])
        return _render_threads


class EyeRenderer(mujoco.Renderer):
    """mujoco.Renderer on its render thread's kept GL context instead of a context of its own:
    the same scene, the same drawing and the same decoding of depth and segmentation (the
    parent's `render`), so the same bytes. Made, used and closed on that thread only."""

    def __init__(self, model, height, width, context):
        # What mujoco.Renderer.__init__ (3.3.7, pinned) does, but with `context`.
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"image {width}x{height} > the model's offscreen framebuffer "
                             f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
        self._width = width
        self._height = height
        self._model = model
        self._scene = mujoco.MjvScene(model=model, maxgeom=10000)
        self._scene_option = mujoco.MjvOption()
        self._rect = _render.MjrRect(0, 0, width, height)
        self._gl_context = context
        context.make_current()
        self._mjr_context = _render.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        self._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._depth_rendering = False
        self._segmentation_rendering = False

    def render(self, *, out=None):
        # Several renderers share the context: each draws into and reads from its own
        # offscreen buffer, bound here, not the one the last renderer left bound.
        _render.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
        return super().render(out=out)

    def close(self):
        # The context is the thread's, not this renderer's: only the renderer's own GL objects go.
        self._gl_context = None
        super().close()


class Sim:
    def __init__(self, xml, width, height, labelled_bodies, robot_home=None, assets=None):
        # `assets`: the files the model reads (meshes, textures) by the name it gives them.
        scene = mujoco.MjSpec.from_string(xml, assets=assets or None)
        attach_meshes(scene)
        if robot_home is None:
            self.model = scene.compile()
        else:
            self.model = compose_panda(scene, robot_home)
        self.data = mujoco.MjData(self.model)
        self.arm_qpos = [self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS] if robot_home is not None else []
        self.arm_dof = [self.model.jnt_dofadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS] if robot_home is not None else []
        if robot_home is not None:
            for i, adr in enumerate(self.arm_qpos):
                self.data.qpos[adr] = robot_home[i]
                self.data.ctrl[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"arm/joint{i + 1}")] = robot_home[i]
        # Looked up once: inverse kinematics asks for the gripper's pose and Jacobian tens of
        # thousands of times a job, and the lookups cost more than MuJoCo's kinematics.
        self.grip_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, GRIP_SITE)
        self.arm_actuators = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"arm/joint{i + 1}") for i in range(len(self.arm_qpos))], dtype=int)
        self.jacobian = (np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv)))
        self.threads = render_threads()
        first = self.threads[0]
        self.renderer = first.call(lambda: EyeRenderer(self.model, height, width, first.context))
        self.helper = None
        # Label of every geom: the index (1-based) of the labelled body it belongs to, or of the
        # nearest labelled ancestor, so that a multi-geom object (or the robot) is one label.
        body_label = np.zeros(self.model.nbody, dtype=np.uint8)
        for label, name in enumerate(labelled_bodies, start=1):
            body_label[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)] = label
            if name == "robot":
                # The arm is the robot too: one label for all of the robot's own pixels.
                for b in range(self.model.nbody):
                    if mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b).startswith("arm/"):
                        body_label[b] = label
        for b in range(1, self.model.nbody):
            if body_label[b] == 0:
                body_label[b] = body_label[self.model.body_parentid[b]]
        self.geom_label = np.concatenate([body_label[self.model.geom_bodyid], [0]]).astype(np.uint8)
        mujoco.mj_forward(self.model, self.data)
        # A scratch state for inverse kinematics: poses and Jacobians of trial joint angles
        # without touching the simulation.
        self.scratch = mujoco.MjData(self.model)
        # What `kinematics` reads and writes, looked up once: it is called about fifteen times a
        # control tick, and taking MuJoCo's arrays afresh (each access makes a numpy view) and
        # indexing them by lists cost more than the kinematics (37 µs a call against 7 µs of
        # MuJoCo's; 16 µs with these). The arm's joints are one subtree, so their coordinates
        # are consecutive and slices pick them (views that stay current); an arm whose are not
        # is indexed afresh at each call. The values are the same either way.
        def consecutive(indices):
            if len(indices) and all(int(b) == int(a) + 1 for a, b in zip(indices, indices[1:])):
                return slice(int(indices[0]), int(indices[-1]) + 1)
            return np.asarray(indices, dtype=int)
        self.arm_qpos_at = consecutive(self.arm_qpos)
        arm_dof_at = consecutive(self.arm_dof)
        i = self.grip_site
        jacp, jacr = self.jacobian
        self.arm_dof_at = arm_dof_at
        jac_arm = (jacp[:, arm_dof_at], jacr[:, arm_dof_at]) if isinstance(arm_dof_at, slice) else None
        self.kinematics_views = None if robot_home is None else (
            self.scratch.qpos, self.scratch.site_xpos[i], self.scratch.site_xmat[i],
            jac_arm, np.empty(3 + 9 + 2 * 3 * len(self.arm_dof)))

    def step(self, n):
        mujoco.mj_step(self.model, self.data, nstep=n)

    def time(self):
        return float(self.data.time)

    def set_control(self, actuator, value):
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator)
        if i < 0:
            raise KeyError(f"no actuator named {actuator!r}")
        self.data.ctrl[i] = value

    def render(self, f, *args):
        """`f(renderer, *args)` on the first render thread, with this simulator's renderer."""
        return self.threads[0].call(f, self.renderer, *args)

    def rgb(self, camera):
        return self.render(render_rgb, self.data, camera)

    def images(self, cameras):
        """(rgb, depth, labels) of each camera, as `rgb`, `depth` and `labels` give them: the
        first on the first render thread, the second at the same time on the second (its
        renderer made at the first call), any more after them."""
        if len(cameras) < 2:
            return [self.render(render_all, self.data, c, self.geom_label) for c in cameras]
        other = self.threads[1]
        if self.helper is None:
            height, width = self.renderer.height, self.renderer.width
            self.helper = other.call(lambda: EyeRenderer(self.model, height, width, other.context))
        second = other.submit(render_all, self.helper, self.data, cameras[1], self.geom_label)
        try:
            first = self.render(render_all, self.data, cameras[0], self.geom_label)
        finally:
            second = second.result()
        rest = [self.render(render_all, self.data, c, self.geom_label) for c in cameras[2:]]
        return [first, second] + rest

    def quick_rgb(self, camera):
        return self.render(render_quick_rgb, self.data, camera)

    def depth(self, camera):
        return self.render(render_depth, self.data, camera)

    def labels(self, camera):
        return self.render(render_labels, self.data, camera, self.geom_label)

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

    def arm_joints(self):
        return [float(self.data.qpos[a]) for a in self.arm_qpos]

    def set_arm_targets(self, q):
        self.data.ctrl[self.arm_actuators[: len(q)]] = q

    def set_gripper(self, opening):
        """Finger opening per finger, metres (0 closed, 0.04 open)."""
        self.set_control("arm/hand/gripper_finger_joint1", opening)
        self.set_control("arm/hand/gripper_finger_joint2", -opening)

    def grip_pose(self):
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, GRIP_SITE)
        return list(self.data.site_xpos[i]) + list(self.data.site_xmat[i])

    def joint_positions(self):
        """(name, position) of every hinge and slide joint: the head's lean, the arm, the fingers."""
        m = self.model
        out = []
        for j in range(m.njnt):
            if m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                out.append((mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}", float(self.data.qpos[m.jnt_qposadr[j]])))
        return out

    def arm_limits(self):
        """(low, high) of each arm joint, radians."""
        return [[float(v) for v in self.model.jnt_range[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)]] for j in ARM_JOINTS]

    def kinematics(self, q):
        """The gripper site's position (3), orientation (9) and 6×7 Jacobian (42) with the arm at
        joint angles `q` and everything else where it is, computed on the scratch state."""
        m, d, i, (jacp, jacr) = self.model, self.scratch, self.grip_site, self.jacobian
        if self.kinematics_views is None:
            raise KeyError("the scene has no arm")
        qpos, xpos, xmat, jac_arm, out = self.kinematics_views
        if len(q) != len(self.arm_qpos):
            raise ValueError(f"{len(q)} joint angles for an arm of {len(self.arm_qpos)} joints")
        qpos[:] = self.data.qpos
        qpos[self.arm_qpos_at] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, i)
        jacp_arm, jacr_arm = jac_arm or (jacp[:, self.arm_dof_at], jacr[:, self.arm_dof_at])
        out[0:3] = xpos
        out[3:12] = xmat
        n = jacp_arm.size
        out[12:12 + n] = jacp_arm.ravel()
        out[12 + n:] = jacr_arm.ravel()
        return out.tolist()

    def contacts(self):
        """The bodies in contact now, as (body, body) name pairs."""
        m, d = self.model, self.data
        name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or "world"
        return [(name(c.geom1), name(c.geom2)) for c in d.contact[: d.ncon]]

    def touching(self, body):
        """Which fingers touch `body` now: (left, right)."""
        pairs = self.contacts()
        # A mesh object's geoms sit in robosuite's body inside ours (`object:NAME/object`).
        ours = lambda name: name == body or name.startswith(body + "/")
        touches = lambda fingers: any((a in fingers and ours(b)) or (b in fingers and ours(a)) for a, b in pairs)
        return touches(LEFT_FINGER), touches(RIGHT_FINGER)

    def grasp(self, body):
        """Welds `body` to the hand where it is now, if both fingers touch it; whether it did."""
        if not all(self.touching(body)):
            return False
        m, d = self.model, self.data
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp:{body}")
        h = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, HAND)
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        # The weld holds body2's pose in body1's frame (relpose: position, then quaternion).
        hq_inv = np.zeros(4)
        mujoco.mju_negQuat(hq_inv, d.xquat[h])
        rel_pos = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_pos, d.xpos[b] - d.xpos[h], hq_inv)
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, hq_inv, d.xquat[b])
        m.eq_data[i][0:3] = 0.0
        m.eq_data[i][3:6] = rel_pos
        m.eq_data[i][6:10] = rel_quat
        m.eq_data[i][10] = 1.0
        d.eq_active[i] = 1
        return True

    def touch(self):
        """The touch sensors' readings, newtons: left fingertip, right fingertip, palm."""
        m = self.model
        out = []
        for name in TOUCH_SITES:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if i < 0:
                raise KeyError("the scene has no arm (no touch sensors)")
            out.append(float(self.data.sensordata[m.sensor_adr[i]]))
        return out

    def finger_positions(self):
        """Where the two fingers are (left, right), as world positions of their bodies."""
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f[0]) for f in (LEFT_FINGER, RIGHT_FINGER)]
        return [list(self.data.xpos[i]) for i in ids]

    def release(self):
        """Lets go of whatever is welded to the hand."""
        for i in range(self.model.neq):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, i) or ""
            if name.startswith("grasp:"):
                self.data.eq_active[i] = 0

    def set_mocap(self, body, position):
        """Puts the mocap body `body` (another agent's hand) at `position` (x, y, z)."""
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if i < 0 or self.model.body_mocapid[i] < 0:
            raise KeyError(f"no mocap body named {body!r}")
        self.data.mocap_pos[self.model.body_mocapid[i]] = position

    def recolour(self, prefix, rgba):
        """Paints every geom of the bodies whose names start with `prefix` in `rgba`, dropping
        their materials (a glove on the robot's hand): what the eyes see changes, nothing else."""
        m = self.model
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or ""
            if name.startswith(prefix) and m.geom_rgba[g][3] > 0:
                m.geom_matid[g] = -1
                m.geom_rgba[g] = rgba

    def set_noslip(self, iterations):
        """No-slip solver iterations (raised while lifting, 0 otherwise)."""
        self.model.opt.noslip_iterations = int(iterations)

    def snapshot(self):
        """Everything the physics goes on from: a copy of the data (the state, the solver's warm
        start and the quantities derived from them, so that what is read next is read alike),
        the grasp welds' poses and the no-slip setting, both of which actions change in the model."""
        return (copy.copy(self.data), self.model.eq_data.copy(), int(self.model.opt.noslip_iterations))

    def restore(self, snapshot):
        """Back to `snapshot`: the simulation goes on exactly as it did from there."""
        data, eq_data, noslip = snapshot
        self.data = copy.copy(data)
        self.model.eq_data[:] = eq_data
        self.model.opt.noslip_iterations = noslip

    def state_hash(self):
        h = hashlib.sha256()
        for a in (self.data.qpos, self.data.qvel, self.data.act, np.array([self.data.time])):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()

    def close(self):
        helper, self.helper = self.helper, None
        try:
            if helper is not None:
                self.threads[1].call(helper.close)
        finally:
            self.threads[0].call(self.renderer.close)
