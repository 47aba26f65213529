"""The ``table`` reference kind: a trajectory given at times t_k by joint values q_k (a CSV or
NPZ file, :func:`load_table`), interpolated by a C2 cubic spline (:func:`cubic_spline`: clamped,
at rest at both ends, or natural), so that y_d' and y_d'' are consistent with y_d. The extremes of
each cubic are exact (:func:`cubic_range`), so the box check covers every segment however short.
The spline is shared: ruckig waypoints (:mod:`blf_mujoco.references.waypoints`) and the
``cartesian`` kind (:mod:`blf_mujoco.references.cartesian`) join their samples with it. A file's
size and the spline's are checked against the memory before they are read or built
(:mod:`blf_mujoco.resources`)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from blf_mujoco import resources
from blf_mujoco.references.base import Reference, ReferenceContext, block_times, register_reference
from blf_mujoco.schema import StrictModel
from blf_mujoco.shipped import SCENARIOS_DIR


def cubic_spline(t: np.ndarray, y: np.ndarray, boundary: str = "clamped") -> np.ndarray:
    """Coefficients (4, K - 1, n) of the C2 cubic spline through (t_k, y_k): on [t_k, t_k+1],
    y = c0 + c1 x + c2 x^2 + c3 x^3 with x = t - t_k. ``boundary``: ``"clamped"`` (y' = 0 at
    both ends) or ``"natural"`` (y'' = 0 at both ends). Solved for the second derivatives
    M_k by the Thomas algorithm (numpy; no scipy)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    K = len(t)
    h = np.diff(t)
    slope = np.diff(y, axis=0) / h[:, None]
    # Tridiagonal system sub_k M_{k-1} + diag_k M_k + sup_k M_{k+1} = rhs_k, k = 0 .. K-1.
    sub, diag, sup = np.zeros(K), np.ones(K), np.zeros(K)
    rhs = np.zeros_like(y)
    sub[1:-1], diag[1:-1], sup[1:-1] = h[:-1], 2 * (h[:-1] + h[1:]), h[1:]
    rhs[1:-1] = 6 * (slope[1:] - slope[:-1])
    if boundary == "clamped":  # y'(t_0) = y'(t_K-1) = 0
        diag[0], sup[0], rhs[0] = 2 * h[0], h[0], 6 * slope[0]
        sub[-1], diag[-1], rhs[-1] = h[-1], 2 * h[-1], -6 * slope[-1]
    elif boundary != "natural":
        raise ValueError(f"unknown boundary {boundary!r}")
    # Forward sweep, back substitution.
    c, d = np.zeros(K), np.zeros_like(y)
    c[0], d[0] = sup[0] / diag[0], rhs[0] / diag[0]
    for k in range(1, K):
        m = diag[k] - sub[k] * c[k - 1]
        c[k] = sup[k] / m
        d[k] = (rhs[k] - sub[k] * d[k - 1]) / m
    M = np.zeros_like(y)
    M[-1] = d[-1]
    for k in range(K - 2, -1, -1):
        M[k] = d[k] - c[k] * M[k + 1]
    hh = h[:, None]
    return np.stack([y[:-1], slope - hh * (2 * M[:-1] + M[1:]) / 6, M[:-1] / 2, (M[1:] - M[:-1]) / (6 * hh)])


def _cubic_points(c0, c1, c2, c3, h) -> tuple[np.ndarray, np.ndarray]:
    """(X, V): the points x in [0, h] where c0 + c1 x + c2 x^2 + c3 x^3 can have its extremes
    (both ends and the real roots of the derivative inside), stacked on a first axis of 4, and
    the values there; a candidate that does not exist repeats x = 0."""
    c0, c1, c2, c3, h = np.broadcast_arrays(*(np.asarray(x, float) for x in (c0, c1, c2, c3, h)))
    a, b, c = 3 * c3, 2 * c2, c1  # derivative a x^2 + b x + c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        qq = -0.5 * (b + np.copysign(sq, b))  # roots qq / a and c / qq, without cancellation
        quad = a != 0
        r1 = np.where(quad, qq / a, -c / b)
        r2 = np.where(quad, c / qq, -c / b)
    xs = [np.zeros_like(h), h]
    for r in (r1, r2):
        ok = np.isfinite(r) & (r > 0) & (r < h) & (disc >= 0)
        xs.append(np.where(ok, r, 0.0))
    X = np.stack(xs)
    return X, c0 + X * (c1 + X * (c2 + X * c3))


def _cubic_extremes(c0, c1, c2, c3, h):
    """max abs of c0 + c1 x + c2 x^2 + c3 x^3 on x in [0, h], per segment and joint (exact: the
    ends and the real roots of the derivative inside)."""
    return np.abs(_cubic_points(c0, c1, c2, c3, h)[1]).max(axis=0)


def _cubic_max_abs(c0, c1, c2, c3, h) -> tuple[np.ndarray, np.ndarray]:
    """max abs of the cubics (segments on the first axis, joints on the second) over all segments
    per joint, and the segment and x where it is reached: (value (n,), segment (n,), x (n,))."""
    X, V = _cubic_points(c0, c1, c2, c3, h)
    V = np.abs(V).reshape(-1, V.shape[-1])  # (4 S, n)
    X = X.reshape(-1, X.shape[-1])
    i = np.argmax(V, axis=0)
    cols = np.arange(V.shape[-1])
    return V[i, cols], i % c0.shape[0], X[i, cols]


def cubic_range(c0, c1, c2, c3, h) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lo, x_lo, hi, x_hi): min and max of each cubic c0 + c1 x + c2 x^2 + c3 x^3 on [0, h] (exact)
    and where they are reached, per segment and joint."""
    X, V = _cubic_points(c0, c1, c2, c3, h)
    i, k = np.argmin(V, axis=0), np.argmax(V, axis=0)
    take = lambda A, j: np.take_along_axis(A, j[None], axis=0)[0]  # noqa: E731
    return take(V, i), take(X, i), take(V, k), take(X, k)


class Table(Reference):
    """A trajectory given at times t_k (s, first 0, increasing) by joint values q_k, interpolated
    by a C2 cubic spline (clamped: at rest at both ends, or natural); after the last time y_d
    holds the last value with y_d' = y_d'' = 0: with ``clamped`` only y_d'' jumps there, with
    ``natural`` y_d' too (use it only where the horizon ends by the last time)."""

    check_key = "reference.file"

    def __init__(self, t, q, boundary: str = "clamped"):
        self.t = np.asarray(t, float)
        self.q = np.asarray(q, float)
        self.n = self.q.shape[1]
        self.boundary = boundary
        self.coef = cubic_spline(self.t, self.q, boundary)  # (4, K - 1, n)
        self._h = np.diff(self.t)
        self._end = self.q[-1].copy()  # y_d after the last time: the last value, at rest

    def _fill_times(self, t, yd, yd_dot, yd_ddot) -> None:
        t = np.asarray(t, float)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self._h) - 1)
        after = t >= self.t[-1]
        x = (np.minimum(t, self.t[-1]) - self.t[k])[:, None]
        c0, c1, c2, c3 = self.coef[0][k], self.coef[1][k], self.coef[2][k], self.coef[3][k]
        yd[:] = c0 + x * (c1 + x * (c2 + x * c3))
        yd_dot[:] = c1 + x * (2 * c2 + x * (3 * c3))
        yd_ddot[:] = 2 * c2 + x * (6 * c3)
        if after.any():
            yd[after] = self._end
            yd_dot[after] = 0.0
            yd_ddot[after] = 0.0

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        self._fill_times(block_times(k0, dt, yd.shape[0]), yd, yd_dot, yd_ddot)

    def bounds(self):
        c0, c1, c2, c3 = self.coef
        h = self._h[:, None]
        A = _cubic_extremes(c0, c1, c2, c3, h).max(axis=0)
        Y = _cubic_extremes(c1, 2 * c2, 3 * c3, np.zeros_like(c3), h).max(axis=0)
        return np.maximum(A, np.abs(self._end)), Y

    def _segments(self, t_end: float) -> tuple[np.ndarray, np.ndarray]:
        """The segments y_d runs through over [0, t_end] and the part of each it covers (s)."""
        starts = self.t[:-1]
        horizon = min(float(t_end), self.cycle) if getattr(self, "loop", False) else float(t_end)
        used = np.flatnonzero(starts < horizon)
        return used, np.minimum(self._h[used], horizon - starts[used])

    def extremes(self, t_end: float, q_center):
        """Exact: the extremes of each cubic (and of its derivative) over the part of its segment
        inside [0, t_end], every segment however short (the held end value is the last knot)."""
        q_center = np.broadcast_to(np.asarray(q_center, float), (self.n,))
        used, h = self._segments(t_end)
        c0, c1, c2, c3 = (c[used] for c in self.coef)
        h = h[:, None]
        A, kA, xA = _cubic_max_abs(c0 - q_center, c1, c2, c3, h)
        Y, kY, xY = _cubic_max_abs(c1, 2 * c2, 3 * c3, np.zeros_like(c3), h)
        return A, self.t[used][kA] + xA, Y, self.t[used][kY] + xY

    def peak_acceleration(self, t_end: float, dt: float | None = None) -> np.ndarray:
        """max abs(y_d'') per joint over [0, t_end], exact (y_d'' is linear on each segment)."""
        used, h = self._segments(t_end)
        c2, c3 = self.coef[2][used], self.coef[3][used]
        acc = np.maximum(np.abs(2 * c2), np.abs(2 * c2 + 6 * c3 * h[:, None]))
        return acc.max(axis=0) if acc.size else np.zeros(self.n)

    def period(self):
        return None


def load_table(file: str, n: int, key: str = "reference.file") -> tuple[np.ndarray, np.ndarray]:
    """(t, q) of a CSV (columns t, q_1 .. q_n; '#' comments and one header row allowed) or an NPZ
    (arrays ``t`` and ``q``) file; ``file`` is absolute, relative to the current directory or,
    failing that, to the shipped scenarios folder. Problems raise ConfigValueError naming ``key``."""
    from pathlib import Path

    from blf_mujoco.errors import ConfigValueError

    path = Path(file).expanduser()
    if not path.is_absolute() and not path.is_file():
        shipped = SCENARIOS_DIR / path
        if shipped.is_file():
            path = shipped
    if not path.is_file():
        raise ConfigValueError(key, f"no such file: {file!r}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            t, q = _read_npz(path, file, key)
        elif suffix in (".csv", ".txt"):
            size = path.stat().st_size  # parsed into Python floats: 11 x the text, measured on a 14 MB CSV
            resources.check_bytes(key, CSV_BYTES_PER_BYTE * size, f"{file!r} ({resources.human(size)} of text)")
            text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (as spreadsheets write) is not data
            lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
            if lines and not _is_numeric_row(lines[0]):
                lines = lines[1:]  # a header row
            if not lines:
                raise ConfigValueError(key, f"{file!r}: no data rows (expected rows t, q_1 .. q_n)")
            rows = [[float(x) for x in ln.split(",")] for ln in lines]
            width = {len(r) for r in rows}
            if len(width) > 1:
                raise ConfigValueError(key, f"{file!r}: rows of different lengths {sorted(width)}")
            data = np.array(rows, float).reshape(len(rows), -1)
            t, q = data[:, 0], data[:, 1:]
        else:
            raise ConfigValueError(key, f"{file!r}: expected a .csv or .npz file")
    except ConfigValueError:
        raise
    except UnicodeDecodeError as exc:
        raise ConfigValueError(key, f"cannot read {file!r}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x})") from None
    except (ValueError, OSError) as exc:
        raise ConfigValueError(key, f"cannot read {file!r}: {exc}") from None
    if q.ndim == 1:
        q = q[:, None]
    if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise ConfigValueError(key, f"{file!r}: t must be one column and q one row per t "
                                    f"(got t {t.shape}, q {q.shape})")
    if q.shape[1] != n:
        raise ConfigValueError(key, f"{file!r}: expected {n} q columns (one per joint) after t, got {q.shape[1]}")
    if t.shape[0] < 2:
        raise ConfigValueError(key, f"{file!r}: needs at least 2 rows, got {t.shape[0]}")
    if not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise ConfigValueError(key, f"{file!r}: contains NaN or infinite values")
    if t[0] != 0.0:
        raise ConfigValueError(key, f"{file!r}: the first time must be 0, got {float(t[0])!r}")
    if not (np.diff(t) > 0).all():
        i = int(np.argmin(np.diff(t) > 0)) + 1
        raise ConfigValueError(key, f"{file!r}: times must increase (row {i}: t = {float(t[i])!r} after {float(t[i - 1])!r})")
    check_spline_bytes(key, len(t), n, f"a spline through the {len(t)} rows of {file!r}")
    return t, q


#: Bytes of memory per byte of a CSV table while it is parsed (the text, its lines, Python floats):
#: 11 measured on a 14 MB CSV of 500 000 rows of 3 numbers; 16 with a margin.
CSV_BYTES_PER_BYTE = 16


def spline_bytes(knots: int, n: int) -> int:
    """Bytes of a :class:`Table` of ``knots`` rows of n joints: t, q, the (4, K - 1, n) coefficients
    and the tridiagonal solve's arrays (16 entries per knot and joint, with a margin)."""
    return resources.WORD * knots * 16 * (n + 1)


def check_spline_bytes(key: str, knots: int, n: int, what: str) -> None:
    """:func:`blf_mujoco.resources.check_bytes` for a spline of ``knots`` knots, before it is built."""
    resources.check_bytes(key, spline_bytes(knots, n), what)


def _read_npz(path, file: str, key: str) -> tuple[np.ndarray, np.ndarray]:
    """Arrays ``t`` and ``q`` of an NPZ archive (a zip of .npy arrays), as real floats; anything
    else (not a zip, a single .npy renamed, a damaged archive, pickled objects, complex or non-numeric
    arrays) is one ConfigValueError naming ``key``. The arrays' size is checked against the memory
    before they are read."""
    import zipfile

    from blf_mujoco.errors import ConfigValueError

    with open(path, "rb") as fh:
        magic = fh.read(6)
    if magic == b"\x93NUMPY":
        raise ConfigValueError(key, f"{file!r} is a single .npy array, not an .npz archive (expected arrays 't' and 'q': "
                                    f"numpy.savez(file, t=t, q=q))")
    if not zipfile.is_zipfile(path):
        raise ConfigValueError(key, f"{file!r} is not an .npz archive (a zip of .npy arrays 't' and 'q')")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [a for a in ("t", "q") if a not in z.files]
            if missing:
                raise ConfigValueError(key, f"{file!r} has no array {missing[0]!r} (expected arrays 't' and 'q')")
            size = sum(i.file_size for i in z.zip.infolist()  # uncompressed bytes
                       if i.filename in ("t", "q", "t.npy", "q.npy"))
            resources.check_bytes(key, 2 * size, f"{file!r} ({resources.human(size)} of arrays)")
            arrays = {"t": z["t"], "q": z["q"]}
    except ConfigValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile, numpy's format reader: whatever a damaged file raises
        raise ConfigValueError(key, f"cannot read {file!r}: {type(exc).__name__}: {exc}") from None
    for name, a in arrays.items():
        if np.iscomplexobj(a):
            raise ConfigValueError(key, f"{file!r}: array {name!r} is complex ({a.dtype}): t and q must be real numbers")
        if a.dtype.kind not in "biuf":
            raise ConfigValueError(key, f"{file!r}: array {name!r} holds {a.dtype} values, not numbers")
    return np.asarray(arrays["t"], float), np.asarray(arrays["q"], float)


def _is_numeric_row(line: str) -> bool:
    try:
        [float(x) for x in line.split(",")]
    except ValueError:
        return False
    return True


class TableRefCfg(StrictModel):
    kind: Literal["table"]
    file: str  # CSV (t, q_1 .. q_n) or NPZ (t, q)
    boundary: Literal["clamped", "natural"] = "clamped"


@register_reference("table", TableRefCfg, "a CSV/NPZ table of t, q interpolated by a C2 cubic spline",
                    path_fields=("file",))
def _build_table(p: TableRefCfg, ctx: ReferenceContext) -> Reference:
    t, q = load_table(p.file, ctx.n)
    with np.errstate(all="ignore"):  # a degenerate table gives non-finite values: check() says so, once
        return Table(t, q, p.boundary)
