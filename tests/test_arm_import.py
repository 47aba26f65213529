"""blf_mujoco.arms.importer (and arms.erd): arms from any MJCF or URDF file, and every fixed-base arm of example-robot-data."""

import shutil
import struct

import mujoco
import numpy as np
import pytest

from blf_mujoco import arms

ERD = arms.erd_arms()


def _write_stl(path, scale=0.03):
    """A binary STL tetrahedron."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * scale
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(faces)))
        for a, b, c in faces:
            n = np.cross(v[b] - v[a], v[c] - v[a])
            f.write(struct.pack("<12fH", *n, *v[a], *v[b], *v[c], 0))


MJCF = """<mujoco model="toy">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <option integrator="implicitfast" timestep="0.002"/>
  <default>
    <default class="toy">
      <joint damping="0.5" armature="0.01" frictionloss="0.2"/>
      <position kp="100" forcerange="-20 20" ctrlrange="-3 3"/>
      <default class="visual"><geom type="mesh" contype="0" conaffinity="0" group="2" density="0"/></default>
      <default class="collision"><geom type="capsule" size="0.03" group="3"/></default>
      <default class="finger"><joint type="slide" range="0 0.04" damping="1"/></default>
    </default>
  </default>
  <asset>
    <mesh name="link" file="link.stl"/>
    <mesh name="cover" file="cover.dae"/>
  </asset>
  <worldbody>
    <body name="base" childclass="toy">
      <geom class="visual" mesh="link"/>
      <body name="l1" pos="0 0 0.1">
        <joint name="j1" axis="0 0 1" range="-2.8 2.8" actuatorfrcrange="-30 30"/>
        <geom class="visual" mesh="link"/>
        <geom class="visual" mesh="cover"/>
        <geom class="collision" fromto="0 0 0 0 0 0.3" mass="1.5"/>
        <body name="l2" pos="0 0 0.3" euler="0 0 0.3">
          <joint name="j2" axis="0 1 0" range="-1.5 1.5"/>
          <geom class="collision" fromto="0 0 0 0 0 0.3" mass="1"/>
          <body name="l3" pos="0 0 0.3">
            <joint name="j3" axis="1 1 0" pos="0 0 0.02" range="-2 2"/>
            <geom class="collision" fromto="0 0 0 0 0 0.2" mass="0.5"/>
            <body name="hand" pos="0 0 0.25" quat="0.9 0 0.3 0.1">
              <geom class="collision" size="0.02" fromto="0 -0.04 0 0 0.04 0" mass="0.3"/>
              <site name="tcp" pos="0 0 0.08"/>
              <body name="left_finger" pos="0 0.01 0.05">
                <joint name="finger_left" class="finger" axis="0 1 0"/>
                <geom class="collision" size="0.005" fromto="0 0 0 0 0 0.04" mass="0.05"/>
              </body>
              <body name="right_finger" pos="0 -0.01 0.05">
                <joint name="finger_right" class="finger" axis="0 -1 0"/>
                <geom class="collision" size="0.005" fromto="0 0 0 0 0 0.04" mass="0.05"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="split"><joint joint="finger_left" coef="0.5"/><joint joint="finger_right" coef="0.5"/></fixed>
  </tendon>
  <equality>
    <joint name="fingers" joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <position class="toy" name="a1" joint="j1" gear="2"/>
    <position class="toy" name="a2" joint="j2"/>
    <motor name="a3" joint="j3" gear="10" ctrlrange="-1 1"/>
    <general name="grip" tendon="split" ctrlrange="0 255" gainprm="0.01" biastype="affine" biasprm="0 -100 -10"/>
  </actuator>
  <sensor>
    <jointpos name="grip_pos" joint="finger_left"/>
    <actuatorfrc name="a1_frc" actuator="a1"/>
    <framepos name="tcp_pos" objtype="site" objname="tcp"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0.1 0.2 0.3 0.02 0.02" ctrl="0.1 0.2 0 0"/>
    <key name="up" qpos="0 0 0 0 0"/>
  </keyframe>
</mujoco>
"""


@pytest.fixture
def toy(tmp_path):
    (tmp_path / "assets").mkdir()
    _write_stl(tmp_path / "assets" / "link.stl")
    path = tmp_path / "toy.xml"
    path.write_text(MJCF)
    return path


def _steps_quietly(model, seconds=1.0):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()


def test_menagerie_style_mjcf(toy):
    spec, lim, report = arms.load_arm(toy, joints=["j1", "j2", "j3"])
    model = arms.compile_plant(spec, np.array([5.0, 4.0, 3.0]))
    assert arms.check_arm(model) == ["j1", "j2", "j3"]
    assert [model.actuator(i).name for i in range(3)] == ["j1_motor", "j2_motor", "j3_motor"]
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], [5.0, 4.0, 3.0])
    assert (model.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE).all()
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 1.0)
    assert model.neq == 0 and model.ntendon == 0  # the finger coupling went with the fingers
    assert not model.jnt_actfrclimited.any() and (model.dof_frictionloss == 0).all()
    assert model.nsensor == 1 and model.sensor(0).name == "tcp_pos"
    assert model.body("left_finger").id > 0  # welded, not deleted
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert model.camera("side").id >= 0 and model.geom("floor").id >= 0
    # keyframes restricted to the chosen joints, the file's home kept
    np.testing.assert_allclose(model.key("home").qpos, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(model.key("up").qpos, [0, 0, 0])
    # limits: joint range, joint actuatorfrcrange, position forcerange x gear, motor ctrlrange x gear
    np.testing.assert_allclose(lim.q_lo, [-2.8, -1.5, -2.0])
    np.testing.assert_allclose(lim.q_hi, [2.8, 1.5, 2.0])
    assert np.isnan(lim.qd_max).all()
    np.testing.assert_allclose(lim.tau_max, [30.0, 20.0, 10.0])
    assert "actuatorfrcrange" in lim.sources["tau"] and "forcerange" in lim.sources["tau"]
    text = "\n".join(report)
    assert sum("replaced 4 actuator(s)" in r for r in report) == 1
    assert "finger_left (slide)" in text and "finger_right (slide)" in text
    assert "fingers (joint)" in text and "split" in text and "grip_pos" in text and "a1_frc" in text
    assert ".dae" in text  # the cosmetic COLLADA mesh was dropped
    _steps_quietly(model)
    assert arms.inertia_report(arms.compile_nominal(spec.copy()))


def test_default_joints_are_every_hinge_and_slide(toy):
    spec, lim, report = arms.load_arm(toy)
    model = arms.compile_plant(spec, np.ones(5))
    assert arms.check_arm(model) == ["j1", "j2", "j3", "finger_left", "finger_right"]
    assert model.neq == 0 and "fingers (joint)" in "\n".join(report)
    np.testing.assert_allclose(lim.q_hi[3:], 0.04)
    _steps_quietly(model)


def test_locked_joints_place_their_bodies_at_the_value(toy):
    spec, _, report = arms.load_arm(toy, joints=["j1", "j2"], lock={"j3": 0.5, "finger_left": 0.03})
    model = spec.compile()
    assert arms.check_arm(model) == ["j1", "j2"]
    assert "j3=0.5" in "\n".join(report) and "finger_left=0.03" in "\n".join(report)
    ref = mujoco.MjModel.from_xml_path(str(_without_dae(toy)))
    rd, d = mujoco.MjData(ref), mujoco.MjData(model)
    rd.qpos[:] = [0.2, -0.4, 0.5, 0.03, 0.0]
    d.qpos[:] = [0.2, -0.4]
    mujoco.mj_kinematics(ref, rd)
    mujoco.mj_kinematics(model, d)
    for body in ("l3", "hand", "left_finger", "right_finger"):
        np.testing.assert_allclose(d.xpos[model.body(body).id], rd.xpos[ref.body(body).id], atol=1e-9)
        np.testing.assert_allclose(d.xmat[model.body(body).id], rd.xmat[ref.body(body).id], atol=1e-9)
    _steps_quietly(model)


def _without_dae(toy):
    out = toy.with_name("toy_ref.xml")
    out.write_text(MJCF.replace('<mesh name="cover" file="cover.dae"/>', "")
                   .replace('<geom class="visual" mesh="cover"/>', ""))
    return out


def test_home_defaults_to_zero_clamped(tmp_path):
    path = tmp_path / "arm.xml"
    # MJCF's default angle unit is the degree: range 20..60 deg
    path.write_text("""<mujoco><worldbody><body name="a"><joint name="q1" axis="0 1 0" range="20 60"/>
      <geom type="capsule" size="0.02" fromto="0 0 0 0 0 0.3" mass="1"/>
      <body name="b" pos="0 0 0.3"><joint name="q2" type="slide" axis="0 0 1" range="-0.1 0.1"/>
      <geom type="box" size="0.02 0.02 0.02" mass="0.2"/></body></body></worldbody></mujoco>""")
    spec, lim, report = arms.load_arm(path)
    model = arms.compile_plant(spec, np.ones(2))
    np.testing.assert_allclose(model.key("home").qpos, [np.radians(20), 0.0])
    np.testing.assert_allclose(lim.q_hi, [np.radians(60), 0.1])
    assert any("clamped" in r for r in report)
    _steps_quietly(model)


def test_urdf_with_package_paths_against_its_own_folder(tmp_path):
    pkg = tmp_path / "my_arm_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    _write_stl(pkg / "meshes" / "link.stl", 0.05)
    links = "".join(f"""<link name="l{i}"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
        <inertia ixx="0.004" iyy="0.004" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
        <visual><geometry><mesh filename="package://my_arm_description/meshes/link.stl"/></geometry></visual>
        <visual><geometry><mesh filename="../meshes/fancy.dae"/></geometry></visual>
        <collision><geometry><mesh filename="../meshes/link.stl"/></geometry></collision></link>"""
                    for i in (1, 2))
    (pkg / "urdf" / "arm.urdf").write_text(f"""<robot name="my_arm"><link name="base"/>{links}
      <joint name="shoulder" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
        <limit lower="-2" upper="2" velocity="3" effort="40"/></joint>
      <joint name="elbow" type="continuous"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2"/>
        <axis xyz="0 1 0"/><limit velocity="4" effort="20"/><dynamics damping="0.1" friction="0.5"/></joint>
    </robot>""")
    spec, lim, report = arms.load_arm(pkg / "urdf" / "arm.urdf")
    model = arms.compile_plant(spec, np.array([1.0, 1.0]))
    assert arms.check_arm(model) == ["shoulder", "elbow"]
    assert model.nmesh == 1 and model.ngeom == 4 + 1  # 2 visual + 2 collision STL geoms, the floor
    np.testing.assert_allclose(lim.q_lo, [-2.0, np.nan])
    np.testing.assert_allclose(lim.qd_max, [3.0, 4.0])
    np.testing.assert_allclose(lim.tau_max, [40.0, 20.0])
    assert model.dof_frictionloss.tolist() == [0.0, 0.0] and model.dof_damping[1] == pytest.approx(0.1)
    assert any(".dae" in r for r in report)
    _steps_quietly(model)


def test_erd_panda_urdf_with_a_locked_gripper():
    path, chain = ERD["panda"]
    spec, lim, report = arms.load_arm(path, chain, lock={"panda_finger_joint1": 0.02})
    model = arms.compile_plant(spec, np.full(7, 10.0))
    assert arms.check_arm(model) == chain
    assert model.neq == 0 and "panda_finger_joint1=0.02" in "\n".join(report)
    mujoco.mj_kinematics(model, d := mujoco.MjData(model))
    left, hand = d.xpos[model.body("panda_leftfinger").id], d.xpos[model.body("panda_hand").id]
    np.testing.assert_allclose(np.linalg.norm(left - hand), np.hypot(0.02, 0.0584), atol=1e-4)
    np.testing.assert_allclose(lim.tau_max, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(lim.qd_max[:4], 2.175)
    # the same dynamics as the shipped panda (which drops the fingers instead)
    ref = arms.compile_plant(arms.get_model("panda").builder(), np.full(7, 10.0))
    np.testing.assert_allclose(model.body_mass[1:9], ref.body_mass[1:9])
    fingers = model.body("panda_leftfinger").id, model.body("panda_rightfinger").id
    assert model.body_mass.sum() - ref.body_mass.sum() == pytest.approx(model.body_mass[list(fingers)].sum())


def test_a_load_is_cached_per_file_stamp_and_arguments(toy):
    """load_arm hands out copies; the same file and arguments import once; an edited file (another
    size or modification time) is imported again."""
    a, lim_a, rep_a = arms.load_arm(toy, joints=["j1", "j2", "j3"])
    a.joint("j1").damping = [9.0, 0.0, 0.0]
    lim_a.tau_max[:] = -1.0
    rep_a.append("mine")
    b, lim_b, rep_b = arms.load_arm(toy, joints=["j1", "j2", "j3"])
    assert b.joint("j1").damping[0] != 9.0 and (lim_b.tau_max != -1.0).all() and "mine" not in rep_b
    text = toy.read_text()
    toy.write_text(text.replace('name="j2"', 'name="elbow"').replace('joint="j2"', 'joint="elbow"'))
    c, _, _ = arms.load_arm(toy)
    assert "elbow" in [j.name for j in c.joints]


def test_drop_links_is_checked(toy, tmp_path):
    path, _ = ERD["ur5_robot"]
    _one_line_error(r"^ur5_robot\.urdf: links to drop not in the file: nope", path, drop_links=["nope"])
    _one_line_error(r"^toy\.xml: drop_links applies to URDF files only", toy, drop_links=["link1"])


def test_erd_arms_found():
    assert {"panda", "xarm7", "ur5_robot", "ur10_robot", "kinova", "z1"} <= set(ERD)
    assert ERD["z1"][1] == [f"joint{i}" for i in range(1, 7)]  # jointGripper left out
    assert ERD["panda"][1] == [f"panda_joint{i}" for i in range(1, 8)]
    for excluded in ("anymal", "solo12", "tiago", "talos_full_v2", "allegro_right_hand", "baxter",
                     "hextilt_flying_arm_5", "g1_29dof_rev_1_0"):
        assert excluded not in ERD


@pytest.mark.parametrize("name", sorted(ERD))
def test_every_erd_arm_imports(name):
    path, chain = ERD[name]
    spec, lim, report = arms.load_arm(path, chain)
    model = arms.compile_plant(spec, np.full(len(chain), 5.0))
    assert arms.check_arm(model) == chain
    assert model.neq == 0 and model.key("home").id >= 0 and len(lim.tau_max) == len(chain)
    _steps_quietly(model)
    report_i = arms.inertia_report(model)
    assert report_i and all(r["mass"] > 0 and len(r["principal"]) == 3 for r in report_i)


# ---- one-line errors ---------------------------------------------------------------------------


def _one_line_error(match, *args, **kwargs):
    with pytest.raises(ValueError, match=match) as info:
        arms.load_arm(*args, **kwargs)
    assert "\n" not in str(info.value)
    return str(info.value)


def test_errors_are_one_line(toy, tmp_path):
    msg = _one_line_error(r"^toy\.xml: joint 'elbow2': not in the file; joints: j1, j2, j3, finger_left",
                          toy, joints=["j1", "elbow2"])
    assert "finger_right" in msg
    _one_line_error(r"^toy\.xml: joints .*not base to tip", toy, joints=["j2", "j1"])
    _one_line_error(r"^toy\.xml: lock 'j1': is one of the chosen joints", toy, joints=["j1"], lock={"j1": 0})
    _one_line_error(r"^toy\.xml: lock 'nope': not in the file", toy, joints=["j1"], lock={"nope": 0})
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    _one_line_error(r"^broken\.xml: does not parse", bad)
    (tmp_path / "assets" / "link.stl").unlink()
    _one_line_error(r"^toy\.xml: mesh 'link' \(link\.stl\): file not found", toy)
    ball = tmp_path / "ball.xml"
    ball.write_text("""<mujoco><worldbody><body name="a"><freejoint name="root"/>
      <geom type="sphere" size="0.05" mass="1"/><body name="b" pos="0 0 0.2"><joint name="wrist" type="ball"/>
      <geom type="sphere" size="0.05" mass="1"/><body name="c" pos="0 0 0.2"><joint name="j" axis="0 1 0"/>
      <geom type="sphere" size="0.05" mass="1"/></body></body></body></worldbody></mujoco>""")
    _one_line_error(r"^ball\.xml: joint 'wrist': a ball joint cannot be actuated", ball, joints=["wrist"])
    _one_line_error(r"^ball\.xml: joint 'root' \(free, body 'a'\): floating base not supported", ball,
                    joints=["j"])
    urdf = tmp_path / "bad.urdf"
    urdf.write_text("<robot name='r'><link name='a'/><link name='b'")
    _one_line_error(r"^bad\.urdf: does not parse", urdf)
    missing = tmp_path / "missing.urdf"
    missing.write_text("""<robot name="r"><link name="a"/><link name="b"><visual><geometry>
      <mesh filename="package://nowhere_description/meshes/b.stl"/></geometry></visual></link>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><limit lower="-1" upper="1"/></joint>
      </robot>""")
    _one_line_error(r"^missing\.urdf: link 'b' visual mesh 'package://nowhere_description/meshes/b\.stl': "
                    "file not found", missing)
    _one_line_error(r"nope\.xml: file not found", tmp_path / "nope.xml")


def test_erd_urdf_copied_next_to_its_meshes_resolves(tmp_path):
    """A package:// URDF outside the package still finds example-robot-data's meshes."""
    path, chain = ERD["ur5_robot"]
    shutil.copy(path, tmp_path / "ur5.urdf")
    spec, _, _ = arms.load_arm(tmp_path / "ur5.urdf", chain)
    assert spec.compile().nmesh > 0


@pytest.mark.parametrize("erd,name", [("xarm7", "xarm7"), ("ur5_robot", "ur5")])
def test_same_dynamics_as_the_shipped_arm(erd, name):
    """The importer's spec of the URDF's own chain gives the M(q) and bias forces of the shipped arm
    (arms.erd.SHIPPED; Panda differs on purpose: the default import welds the fingers to the hand,
    the shipped row drops them)."""
    path, chain = ERD[erd]
    spec, _, _ = arms.load_arm(path, chain)
    a = arms.compile_nominal(spec)
    b = arms.compile_nominal(arms.get_model(name).builder())
    rng = np.random.default_rng(0)
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    for _ in range(3):
        da.qpos[:] = db.qpos[:] = rng.uniform(-1, 1, a.nq)
        da.qvel[:] = db.qvel[:] = rng.uniform(-1, 1, a.nv)
        mujoco.mj_forward(a, da)
        mujoco.mj_forward(b, db)
        Ma, Mb = np.zeros((a.nv, a.nv)), np.zeros((b.nv, b.nv))
        mujoco.mj_fullM(a, da, Ma)
        mujoco.mj_fullM(b, db, Mb)
        np.testing.assert_allclose(Ma, Mb, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(da.qfrc_bias, db.qfrc_bias, rtol=1e-9, atol=1e-9)


def test_mass_scaling_reaches_geom_derived_inertias(toy):
    spec, _, report = arms.load_arm(toy, joints=["j1", "j2", "j3"])
    m1 = arms.compile_nominal(spec.copy(), 1.0)
    m2 = arms.compile_nominal(spec.copy(), 2.0)
    assert m1.body_mass.sum() == pytest.approx(3.4)
    np.testing.assert_allclose(m2.body_mass, 2 * m1.body_mass)
    np.testing.assert_allclose(m2.body_inertia, 2 * m1.body_inertia)
    assert any("explicit inertials" in r for r in report)


def test_contacts_on_keeps_collisions(toy):
    spec, _, _ = arms.load_arm(toy, joints=["j1", "j2", "j3"], contacts=True)
    model = arms.compile_plant(spec, np.ones(3))
    assert not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert model.geom_contype.any() and model.geom("floor").contype == 1
    _steps_quietly(model)


def test_registry_builders(toy):
    spec = arms.build_erd("ur5_robot", armature=0.01)
    assert arms.check_arm(spec.compile()) == ERD["ur5_robot"][1]
    np.testing.assert_allclose(spec.compile().dof_armature, 0.01)
    assert arms.erd_limits("ur5_robot")["effort"].tolist() == [150, 150, 150, 28, 28, 28]
    p = arms.FileArmParams(file=str(toy), joints=["j1", "j2"], lock={"j3": 0.3})
    assert arms.check_arm(arms.build_file_arm(p).compile()) == ["j1", "j2"]
    np.testing.assert_allclose(arms.file_arm_limits(p)["effort"], [30.0, 20.0])


# ---- numbers that are not finite, mimic joints, inverted limits, locks outside the range -------------


@pytest.mark.parametrize("old,new,match", [
    ('damping="0.5" armature', 'damping="nan" armature',
     r"^toy\.xml: joint in default class 'toy': damping is not finite \('nan'\)$"),
    ('<joint name="j2" axis="0 1 0" range="-1.5 1.5"/>', '<joint name="j2" axis="0 1 0" range="-1.5 1.5" damping="nan"/>',
     r"^toy\.xml: joint 'j2': damping is not finite \('nan'\)$"),
    ('<body name="l2" pos="0 0 0.3"', '<body name="l2" pos="0 0 inf"', r"^toy\.xml: body 'l2': pos is not finite$"),
    ('range="-1.5 1.5"', 'range="nan 1.5"', r"^toy\.xml: joint 'j2': range is not finite"),
    ('fromto="0 0 0 0 0 0.3" mass="1"', 'fromto="0 0 0 0 0 0.3" mass="nan"', r"^toy\.xml: geom in body 'l2': mass is not finite"),
    ('armature="0.01"', 'armature="inf"', r"^toy\.xml: joint 'j1': armature is not finite$"),
    # MuJoCo fails to compile this one (mass below mjMINVAL): the NaN the file states is named instead
    ('<body name="l3" pos="0 0 0.3">', '<body name="l3" pos="0 0 0.3"><inertial pos="0 0 0" mass="nan" diaginertia="1 1 1"/>',
     r"^toy\.xml: inertial in body 'l3': mass is not finite \('nan'\)$"),
    ('<key name="up" qpos="0 0 0 0 0"/>', '<key name="up" qpos="0 0 inf 0 0"/>', r"^toy\.xml: keyframe 'up': qpos is not finite$"),
])
def test_a_number_that_is_not_finite_is_one_line_naming_the_element(toy, old, new, match, caplog):
    toy.write_text(MJCF.replace(old, new))
    _one_line_error(match, toy, joints=["j1", "j2", "j3"])
    assert not [r for r in caplog.records if r.name == "mujoco"]  # MuJoCo's "XML contains a 'NaN'" is not passed on


def test_every_registered_model_gets_the_finite_check():
    model = arms.compile_nominal(arms.get_model("two_link").builder())
    arms.check_arm(model)
    model.dof_damping[1] = np.nan
    with pytest.raises(ValueError, match=rf"^joint '{model.joint(1).name}': damping is not finite$"):
        arms.check_arm(model)
    model.dof_damping[1] = 0.0
    model.body_mass[2] = np.inf
    with pytest.raises(ValueError, match=rf"^body '{model.body(2).name}': mass is not finite$"):
        arms.check_arm(model)


def _urdf(tmp_path, j2_limit='lower="-1.5" upper="1.5"', j3_extra="", name="arm.urdf", dynamics=""):
    links = "".join(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" '
                    'ixy="0" ixz="0" iyz="0"/></inertial></link>' for i in (1, 2, 3))
    path = tmp_path / name
    path.write_text(f"""<robot name="r"><link name="base"/>{links}
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
        <limit lower="-1.5" upper="1.5" effort="20" velocity="2"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
        <limit {j2_limit} effort="10" velocity="2"/>{dynamics}</joint>
      <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
        <limit lower="-1.5" upper="1.5" effort="5" velocity="2"/>{j3_extra}</joint></robot>""")
    return path


def test_urdf_limits_and_dynamics_that_are_not_finite(tmp_path):
    path = _urdf(tmp_path)
    path.write_text(path.read_text().replace('effort="10" velocity="2"', 'effort="10" velocity="inf"'))
    _one_line_error(r"^arm\.urdf: joint 'j2': <limit velocity> is not finite \('inf'\)$", path)
    path.write_text(path.read_text().replace('velocity="inf"', 'velocity="fast"'))
    _one_line_error(r"^arm\.urdf: joint 'j2': <limit velocity> is not a number \('fast'\)$", path)
    _one_line_error(r"^arm\.urdf: dynamics in joint 'j2': damping is not finite \('nan'\)$",
                    _urdf(tmp_path, dynamics='<dynamics damping="nan"/>'))


def test_an_inverted_urdf_limit_names_the_joint(tmp_path):
    path = _urdf(tmp_path, j2_limit='lower="1.5" upper="-1.5"')
    _one_line_error(r"^arm\.urdf: joint 'j2': its URDF <limit> is inverted: lower = 1\.5 > upper = -1\.5$", path)
    _one_line_error(r"inverted", path, joints=["j1"], lock={"j2": 0.0})
    _, lim, report = arms.load_arm(path, joints=["j1", "j3"])  # a removed joint's limits do not matter
    np.testing.assert_allclose(lim.q_hi, [1.5, 1.5])
    # an MJCF range likewise (MuJoCo would ignore it: "no position range" later)
    inv = tmp_path / "inv.xml"
    inv.write_text(MJCF.replace('<joint name="j2" axis="0 1 0" range="-1.5 1.5"/>',
                                '<joint name="j2" axis="0 1 0" range="1.5 -1.5"/>'))
    (tmp_path / "assets").mkdir(exist_ok=True)
    _write_stl(tmp_path / "assets" / "link.stl")
    _one_line_error(r"^inv\.xml: joint 'j2': its range is inverted: 1\.5 > -1\.5$", inv, joints=["j1", "j2"])
    # lower = upper stays "no range" (MuJoCo ignores it too), reported
    _, lim, report = arms.load_arm(_urdf(tmp_path, j2_limit='lower="0" upper="0"'))
    assert np.isnan(lim.q_lo[1]) and any("lower >= upper made unlimited: j2" in r for r in report)


def test_a_mimic_joint_is_welded_by_default_and_refused_as_actuated(tmp_path):
    path = _urdf(tmp_path, j3_extra='<mimic joint="j2" multiplier="1" offset="0"/>')
    spec, _, report = arms.load_arm(path)
    assert arms.check_arm(spec.compile()) == ["j1", "j2"]
    text = "\n".join(report)
    assert "removed <mimic> couplings: j3 (mimics j2)" in text and "j3 (hinge)" in text
    err = _one_line_error(r"^arm\.urdf: joint 'j3': mimics 'j2' \(URDF <mimic>\): it cannot be actuated on its own",
                          path, joints=["j1", "j2", "j3"])
    assert "lock it" in err
    spec, _, _ = arms.load_arm(path, joints=["j1", "j2"], lock={"j3": 0.2})  # locking it is fine
    assert arms.check_arm(spec.compile()) == ["j1", "j2"]


def test_a_lock_outside_the_joint_range_is_refused(toy):
    with pytest.raises(arms.ArmFileError, match=r"^toy\.xml: lock 'j3': 5 rad is outside the joint's range "
                                                      r"\[-2, 2\] rad$") as e:
        arms.load_arm(toy, joints=["j1", "j2"], lock={"j3": 5.0})
    assert e.value.param == "lock.j3"
    with pytest.raises(arms.ArmFileError, match=r"lock 'finger_left': 0\.5 m is outside the joint's range \[0, 0\.04\] m"):
        arms.load_arm(toy, joints=["j1", "j2"], lock={"finger_left": 0.5})
    with pytest.raises(arms.ArmFileError, match=r"lock 'j3': nan is not finite"):
        arms.load_arm(toy, joints=["j1", "j2"], lock={"j3": float("nan")})
    arms.load_arm(toy, joints=["j1", "j2"], lock={"j3": 2.0})  # the end of the range is inside


def test_the_file_arm_builder_names_the_params_key(toy):
    from blf_mujoco.errors import ConfigValueError

    for params, key in [({"joints": ["j1", "nope"]}, "model.params.joints"),
                        ({"joints": ["j1", "j2"], "lock": {"j3": 9.0}}, "model.params.lock.j3"),
                        ({"joints": ["j1", "j2"], "file": "missing.xml"}, "model.params.file")]:
        p = arms.FileArmParams(**{"file": str(toy), **params})
        with pytest.raises(ConfigValueError) as e:
            arms.build_file_arm(p)
        assert e.value.key == key and "\n" not in e.value.message
