"""The C API that blf_mujoco/kernels.py declares by hand, checked against the installed MuJoCo.

kernels.py calls MuJoCo's shared library from numba-compiled code through hand-written
``types.ExternalFunction`` declarations, with ``MjModel._address`` / ``MjData._address`` pointers.
Nothing checks those declarations at compile time: a MuJoCo release that changes a signature or a
struct would silently corrupt results. These tests pin the declarations to the library that is
actually loaded:

* every declared ``mj*`` symbol has the same arity and argument kinds as its prototype in the
  headers shipped with the installed package, and resolves to the same address as in that library;
* the version of the loaded library lies in the range pyproject.toml declares, and that range
  admits nothing beyond the installed minor series (widening it needs a rerun on the new version);
* every compiled kernel that reaches MuJoCo gives the bindings' numbers (bit for bit where the
  same C functions run on the same inputs) on a 7-DOF arm ("panda") and on "one_link", at random
  joint states from a fixed seed;
* the monotonic clock kernel reads CLOCK_MONOTONIC in nanoseconds, as time.monotonic_ns() does.
"""

from __future__ import annotations

import ctypes
import math
import re
import time
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from numba import types

from blf_mujoco import arms, kernels

ROOT = Path(__file__).resolve().parent.parent
MODELS = ("panda", "one_link")
N_STATES = 5  # random joint states per model
SEED = 20240917


# ------------------------------------------------------------------------------------ helpers
def _declarations() -> dict[str, types.ExternalFunction]:
    """Every C function kernels.py declares, by its C symbol (tolerant of added declarations)."""
    out = {}
    for value in vars(kernels).values():
        if isinstance(value, types.ExternalFunction):
            out[value.symbol] = value
    return out


def _header_text() -> str:
    path = Path(mujoco.__file__).resolve().parent / "include" / "mujoco" / "mujoco.h"
    if not path.is_file():
        pytest.skip(f"MuJoCo's headers are not shipped with this install ({path})")
    return path.read_text()


def _prototypes(header: str) -> dict[str, tuple[str, list[str]]]:
    """name -> (return type, [argument types]) of every ``MJAPI`` function in mujoco.h."""
    text = re.sub(r"//[^\n]*", "", header)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    protos = {}
    for ret, name, args in re.findall(r"MJAPI\s+([^;(]*?)\s*\b(\w+)\s*\(([^)]*)\)\s*;", text):
        args = " ".join(args.split())
        arg_list = [] if args in ("", "void") else [a.strip() for a in args.split(",")]
        protos[name] = (" ".join(ret.split()), arg_list)
    return protos


def _c_type_of(decl: str) -> str:
    """The type of one C parameter declaration, without its name: 'const mjtNum* y' -> 'mjtNum*'."""
    decl = decl.replace("const ", "").replace("*", " * ").split("[")[0]
    words = decl.split()
    stars = words.count("*")
    words = [w for w in words if w != "*"]
    if len(words) > 1 and not stars and words[-1] not in ("int", "char", "long", "double"):
        words = words[:-1]  # a named scalar parameter
    elif stars and words and len(words) > 1:
        words = words[:-1]  # a named pointer parameter
    return " ".join(words) + "*" * stars


def _numba_matches(c_type: str, nb_type) -> bool:
    """Whether a numba type passes a C parameter of ``c_type`` correctly on this platform."""
    if c_type.endswith("*"):  # pointers travel as pointer-sized integers
        return isinstance(nb_type, types.Integer) and nb_type.bitwidth == 8 * ctypes.sizeof(ctypes.c_void_p)
    if c_type == "void":
        return nb_type == types.void or nb_type == types.none
    if c_type == "mjtNum":
        return nb_type == types.float64
    if c_type in ("int", "mjtByte", "mjtSize", "size_t"):
        width = {"int": ctypes.c_int, "mjtByte": ctypes.c_ubyte,
                 "size_t": ctypes.c_size_t, "mjtSize": ctypes.c_int64}[c_type]
        return isinstance(nb_type, types.Integer) and nb_type.bitwidth == 8 * ctypes.sizeof(width)
    return False


def _specifier(requirement: str):
    """(name, contains(version_string) -> bool, text) of a PEP 508 requirement string."""
    try:
        from packaging.requirements import Requirement
        from packaging.version import Version
    except ImportError:  # pragma: no cover - packaging is a pytest dependency
        return _small_specifier(requirement)
    req = Requirement(requirement)
    return req.name, (lambda v: req.specifier.contains(Version(v), prereleases=True)), str(req.specifier)


def _small_specifier(requirement: str):
    """Fallback parser for 'name>=a,<b' style requirements (release numbers only)."""
    m = re.match(r"\s*([A-Za-z0-9_.\-]+)\s*(?:\[[^\]]*\])?\s*(.*)", requirement)
    name, rest = m.group(1), m.group(2).split(";")[0]
    clauses = [c.strip() for c in rest.split(",") if c.strip()]

    def rel(v: str) -> tuple[int, ...]:
        parts = tuple(int(x) for x in re.match(r"\d+(?:\.\d+)*", v).group(0).split("."))
        return parts + (0,) * (4 - len(parts))

    ops = {">=": lambda a, b: a >= b, "<=": lambda a, b: a <= b, ">": lambda a, b: a > b,
           "<": lambda a, b: a < b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b}

    def contains(v: str) -> bool:
        for c in clauses:
            op = re.match(r"(~=|==|!=|<=|>=|<|>)", c).group(1)
            bound = c[len(op):].strip()
            if op in ("==", "!=") and bound.endswith(".*"):
                prefix = tuple(int(x) for x in bound[:-2].split("."))
                if (rel(v)[:len(prefix)] == prefix) != (op == "=="):
                    return False
            elif op == "~=":
                b = rel(bound)
                k = len(bound.split(".")) - 1
                if not (rel(v) >= b and rel(v)[:k] == b[:k]):
                    return False
            elif not ops[op](rel(v), rel(bound)):
                return False
        return True

    return name, contains, ",".join(clauses)


def _mujoco_requirement() -> str:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    found = [d for d in deps if re.match(r"\s*mujoco\s*(?:[<>=!~;\[]|$)", d)]
    assert len(found) == 1, f"expected one 'mujoco' dependency in pyproject.toml, found {found}"
    return found[0]


def _compile(name: str) -> mujoco.MjModel:
    return arms.get_model(name).builder().compile()


def _random_state(m: mujoco.MjModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """q inside the joint ranges (or in [-pi, pi] where a joint is unlimited), q' ~ N(0, 1)."""
    q = np.empty(m.nq)
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-math.pi, math.pi)
        q[a] = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo))
    return q, rng.standard_normal(m.nv)


def _plant_data(m: mujoco.MjModel, q: np.ndarray, qd: np.ndarray) -> mujoco.MjData:
    """Fresh data at (q, q') with mj_step1 run, as Plant.reset leaves it."""
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    d.qpos[:] = q
    d.qvel[:] = qd
    mujoco.mj_step1(m, d)
    return d


def _reference_M(m: mujoco.MjModel, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
    """The bindings' M(q): mj_forward on its own data, then mj_fullM."""
    d = mujoco.MjData(m)
    d.qpos[:] = q
    if qd is not None:
        d.qvel[:] = qd
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M


def _assert_same_state(a: mujoco.MjData, b: mujoco.MjData, where: str) -> None:
    for field in ("time", "qpos", "qvel", "qacc", "qacc_warmstart", "ctrl", "qfrc_applied",
                  "qfrc_bias", "qfrc_passive", "qfrc_actuator", "qfrc_constraint", "M", "qLD", "xpos",
                  "xquat"):
        x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
        assert np.array_equal(x, y), f"{where}: {field} differs (max |diff| {np.max(np.abs(x - y)):.3g})"


@pytest.fixture(scope="module", params=MODELS)
def model(request) -> mujoco.MjModel:
    return _compile(request.param)


# ------------------------------------------------------------------------------------ library
def test_loaded_library_version_is_in_the_declared_range():
    name, contains, spec = _specifier(_mujoco_requirement())
    assert name == "mujoco"
    version = mujoco.__version__
    # The bindings, the library they loaded and the headers they were built with all agree.
    assert mujoco.mj_versionString() == version
    assert mujoco.mj_version() == mujoco.mjVERSION_HEADER
    major, minor, patch = (int(x) for x in re.match(r"(\d+)\.(\d+)\.(\d+)", version).groups())
    assert mujoco.mj_version() == major * 1_000_000 + minor * 1_000 + patch
    assert contains(version), f"installed MuJoCo {version} is outside pyproject's 'mujoco{spec}'"
    # kernels.py declares the C API by hand and this file checks it against one minor series:
    # a bound admitting a later series must come with a rerun on it (installed version changes).
    for later in (f"{major}.{minor + 1}.0", f"{major + 1}.0.0"):
        assert not contains(later), (
            f"pyproject's 'mujoco{spec}' admits {later}, beyond the tested MuJoCo {version} series;"
            " rerun tests/test_mujoco_abi.py on that version before widening the bound")


def test_kernels_link_the_bindings_library():
    path = kernels.libmujoco_path()
    lib = ctypes.CDLL(path)
    lib.mj_version.restype = ctypes.c_int
    assert lib.mj_version() == mujoco.mj_version(), path
    header = re.search(r"#define\s+mjVERSION_HEADER\s+(\d+)", _header_text())
    assert header and int(header.group(1)) == mujoco.mj_version()
    import llvmlite.binding as llvm

    for symbol in _declarations():
        if not symbol.startswith("mj"):
            continue
        # numba's linker resolves the symbol to the very function of the library the bindings use.
        assert llvm.address_of_symbol(symbol) == ctypes.cast(getattr(lib, symbol), ctypes.c_void_p).value, symbol


def test_declarations_match_the_headers():
    protos = _prototypes(_header_text())
    decls = _declarations()
    expected = {"mj_step", "mj_step1", "mj_step2", "mj_kinematics", "mj_comPos", "mj_crb",
                "mj_factorM", "mj_fullM", "mj_solveM", "clock_gettime"}
    assert expected <= set(decls), f"declarations missing from kernels.py: {expected - set(decls)}"
    checked = 0
    for symbol, fn in decls.items():
        if not symbol.startswith("mj"):
            continue
        assert symbol in protos, f"{symbol} is declared in kernels.py but not in MuJoCo's mujoco.h"
        ret, args = protos[symbol]
        sig = fn.sig
        assert len(sig.args) == len(args), f"{symbol}: kernels declares {sig}, mujoco.h has ({', '.join(args)})"
        for k, (c_arg, nb) in enumerate(zip(args, sig.args)):
            c_type = _c_type_of(c_arg)
            assert _numba_matches(c_type, nb), f"{symbol} argument {k}: C '{c_arg}' declared as {nb}"
        assert _numba_matches(_c_type_of(ret), sig.return_type), f"{symbol}: returns {ret}, declared {sig.return_type}"
        checked += 1
    assert checked >= len(expected) - 1


# ------------------------------------------------------------------------------------ kernels
def test_mass_matrix_and_solve_match_bindings(model):
    m = model
    n = m.nv
    rng = np.random.default_rng(SEED)
    d = mujoco.MjData(m)
    M = np.zeros((n, n))
    for k in range(N_STATES):
        q, _ = _random_state(m, rng)
        M.fill(np.nan)
        kernels.nominal_mass_matrix(m._address, d._address, d.qpos, q, M)
        M_ref = _reference_M(m, q)
        scale = np.max(np.abs(M_ref))
        assert np.max(np.abs(M - M_ref)) <= 1e-12 * scale, f"state {k}: M differs"
        assert np.array_equal(M, M.T)

        # mj_solveM with the factorisation nominal_mass_matrix left in d.
        y = rng.standard_normal(n)
        rhs = np.zeros(n)
        x = np.full(n, np.nan)
        kernels.plant_true_f(m._address, d._address, y, np.zeros(n), rhs, x)
        x_ref = np.linalg.solve(M_ref, y)
        tol = 1e-12 * np.linalg.cond(M_ref) * np.linalg.norm(x_ref)
        assert np.linalg.norm(x - x_ref) <= tol, f"state {k}: mj_solveM differs from np.linalg.solve"
        x_bind = np.zeros((1, n))
        mujoco.mj_solveM(m, d, x_bind, y[None, :].copy())
        assert np.array_equal(x, x_bind[0]), f"state {k}: mj_solveM differs from the bindings'"


def test_plant_true_f_matches_bindings(model):
    m = model
    n = m.nv
    rng = np.random.default_rng(SEED + 1)
    for k in range(N_STATES):
        q, qd = _random_state(m, rng)
        d = _plant_data(m, q, qd)
        rhs = np.zeros(n)
        f = np.full(n, np.nan)
        kernels.plant_true_f(m._address, d._address, d.qfrc_passive, d.qfrc_bias, rhs, f)
        M_ref = _reference_M(m, q, qd)
        f_ref = np.linalg.solve(M_ref, d.qfrc_passive - d.qfrc_bias)
        tol = 1e-12 * np.linalg.cond(M_ref) * max(np.linalg.norm(f_ref), 1e-300)
        assert np.linalg.norm(f - f_ref) <= tol, f"state {k}: plant_true_f differs"
        assert np.array_equal(rhs, d.qfrc_passive - d.qfrc_bias)


def test_plant_step_is_bit_identical_to_bindings(model):
    m = model
    rng = np.random.default_rng(SEED + 2)
    lo = m.actuator_ctrlrange[:, 0].copy()
    hi = m.actuator_ctrlrange[:, 1].copy()
    for k in range(N_STATES):
        q, qd = _random_state(m, rng)
        a = _plant_data(m, q, qd)  # compiled
        b = _plant_data(m, q, qd)  # bindings
        _assert_same_state(a, b, f"state {k} after mj_step1")
        substeps = 1 + k % 3
        for period in range(4):
            tau = rng.uniform(1.5 * lo, 1.5 * hi)  # some beyond ctrlrange: clipped
            dist = 0.1 * rng.standard_normal(m.nv)
            kernels.plant_step(m._address, a._address, a.ctrl, tau, lo, hi, substeps, a.qfrc_applied,
                               np.stack([np.zeros(m.nv), dist]), 1)  # row 1 of a disturbance block
            np.clip(tau, lo, hi, out=b.ctrl)
            b.qfrc_applied[:] = dist
            mujoco.mj_step2(m, b)
            for _ in range(substeps - 1):
                mujoco.mj_step(m, b)
            mujoco.mj_step1(m, b)
            _assert_same_state(a, b, f"state {k}, period {period}, {substeps} substeps")
        assert np.isclose(a.time, 4 * substeps * m.opt.timestep)
        assert not np.array_equal(a.qpos, q), "the plant did not move"


def test_monotonic_clock_kernel():
    buf = np.full(2, -1, dtype=np.int64)
    before = time.monotonic_ns()
    t0 = kernels.monotonic_ns(buf)
    after = time.monotonic_ns()
    assert buf[0] >= 0 and 0 <= buf[1] < 1_000_000_000, f"clock_gettime did not fill timespec: {buf}"
    assert before <= t0 <= after, (before, t0, after)
    reads = [kernels.monotonic_ns(buf) for _ in range(1000)]
    assert all(y >= x for x, y in zip(reads, reads[1:]))
    time.sleep(0.002)
    before = time.monotonic_ns()
    t1 = kernels.monotonic_ns(buf)
    after = time.monotonic_ns()
    assert t1 - reads[-1] >= 1_500_000  # sleep waits at least 2 ms
    assert before <= t1 <= after, (before, t1, after)  # the same clock (no bound on the time between reads)
