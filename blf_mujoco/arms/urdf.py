"""URDF preprocessing for the importer (:mod:`blf_mujoco.arms.importer`, step 1 of its docstring),
and the one-line errors it raises.

``package://NAME/...`` mesh paths are resolved against the installed example-robot-data
(:func:`package_root`; ``NAME == "example-robot-data"`` or a ``NAME`` folder of its ``robots``),
then against the URDF's own folders (a parent folder called ``NAME``); relative paths against the
URDF's folder. Links listed in ``drop_links`` are removed with the joints that carry them (the
shipped Panda's fingers, blf_mujoco/arms/erd.py); ``<mimic>`` couplings are removed; MuJoCo's URDF
extension is added (keep visuals, no inertia balancing, no fusing of static bodies).
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

READABLE_MESHES = (".stl", ".obj", ".msh")


@lru_cache(maxsize=1)
def package_root() -> Path:
    """The installed ``share/example-robot-data`` folder (raises if the package is missing)."""
    dist = importlib.metadata.distribution("example-robot-data")
    root = Path(dist.locate_file("cmeel.prefix/share/example-robot-data"))
    if not (root / "robots").is_dir():
        raise FileNotFoundError(f"example-robot-data files not found under {root}")
    return root


def one_line(text: str) -> str:
    return "; ".join(s.strip() for s in str(text).splitlines() if s.strip())


class ArmFileError(ValueError):
    """A one-line import error naming the file and the element; ``param`` is the ``[model.params]``
    key it concerns (``file``, ``joints`` or ``lock.<joint>``)."""

    def __init__(self, message: str, param: str = "file"):
        super().__init__(message)
        self.param = param


def err(path: Path, msg: str, param: str = "file") -> ArmFileError:
    return ArmFileError(one_line(f"{path.name}: {msg}"), param)


def finite(value: str, what: str, path: Path) -> float:
    try:
        x = float(value)
    except ValueError:
        raise err(path, f"{what} is not a number ({value!r})") from None
    if not np.isfinite(x):
        raise err(path, f"{what} is not finite ({value!r})")
    return x


# URDF preprocessing


def erd_root() -> Path | None:
    """:func:`package_root`, or None when example-robot-data is not installed."""
    try:
        return package_root()
    except Exception:  # noqa: BLE001 - the package is optional for non-erd files
        return None


def resolve_urdf_path(fn: str, urdf: Path) -> Path:
    if fn.startswith("file://"):
        fn = fn[len("file://"):]
    if fn.startswith("package://"):
        pkg, _, rest = fn[len("package://"):].partition("/")
        candidates = []
        erd = erd_root()
        if erd is not None:
            candidates += [erd / rest] if pkg == "example-robot-data" else [erd / "robots" / pkg / rest]
        candidates += [p / rest for p in urdf.resolve().parents if p.name == pkg]
        candidates += [urdf.parent / rest, urdf.parent.parent / rest]
        for c in candidates:
            if c.is_file():
                return c
        return candidates[0] if candidates else urdf.parent / rest
    p = Path(fn)
    return p if p.is_absolute() else urdf.parent / p


def urdf_limits(root: ET.Element, path: Path) -> dict[str, dict[str, float]]:
    """Per joint, its ``<limit>`` numbers (each finite, else an error naming the joint); a range
    with lower >= upper is no range, and an inverted one (lower > upper) is kept as ``inverted``
    (a chosen or locked joint with one is refused)."""
    out = {}
    for j in root.findall("joint"):
        lim = j.find("limit")
        vals = {}
        if lim is not None:
            for k in ("lower", "upper", "velocity", "effort"):
                if lim.get(k) is not None:
                    vals[k] = finite(lim.get(k), f"joint '{j.get('name')}': <limit {k}>", path)
        if j.get("type") == "continuous" or vals.get("lower", 0.0) >= vals.get("upper", 1.0):
            if j.get("type") != "continuous" and "lower" in vals and "upper" in vals and vals["lower"] > vals["upper"]:
                vals["inverted"] = (vals["lower"], vals["upper"])
            vals.pop("lower", None)  # no range (MuJoCo, too, ignores lower >= upper)
            vals.pop("upper", None)
        out[j.get("name")] = vals
    return out


#: Attributes that hold names or paths, never numbers (a joint may be called "nan").
_NAME_ATTRIBUTES = {"name", "class", "childclass", "file", "filename", "meshdir", "texturedir", "assetdir",
                    "model", "prefix", "joint", "joint1", "joint2", "body", "body1", "body2", "site", "mesh",
                    "material", "texture", "hfield", "tendon", "actuator", "target", "objname", "refname",
                    "link", "type", "parent", "child", "content_type"}


def stated_nan(path: Path) -> str | None:
    """The first element of the file (MJCF or URDF) with an attribute holding NaN, as
    ``tag 'name': attribute is not finite ('nan')``, or None. MuJoCo only warns about a NaN it
    reads (and takes some, a geom's mass, as "not given"): this says where it is."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None

    def walk(el: ET.Element, owner: str) -> str | None:
        here = f"{el.tag} '{el.get('name')}'" if el.get("name") else el.tag + (f" in {owner}" if owner else "")
        for key, value in el.attrib.items():
            if key in _NAME_ATTRIBUTES:
                continue
            if any(tok.lower().lstrip("+-") == "nan" for tok in value.split()):
                return f"{here}: {key} is not finite ({value!r})"
        label = (f"{el.tag} '{el.get('name')}'" if el.get("name") else
                 f"default class '{el.get('class')}'" if el.tag == "default" and el.get("class") else owner)
        for child in el:
            found = walk(child, label)
            if found:
                return found
        return None

    return walk(root, "")


def mimic_joints(root: ET.Element) -> dict[str, str]:
    """URDF joints that follow another through ``<mimic joint=...>``: name -> the joint followed."""
    return {j.get("name"): j.find("mimic").get("joint", "?") for j in root.findall("joint")
            if j.find("mimic") is not None}


def prepare_urdf(path: Path, report: list[str], drop_links: Sequence[str] = ()
                 ) -> tuple[str, dict[str, dict[str, float]], dict[str, str]]:
    """The URDF text ready for MuJoCo, the ``<limit>`` numbers per joint (:func:`urdf_limits`) and
    the mimic joints (:func:`mimic_joints`) of what is left once ``drop_links`` are removed."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise err(path, f"does not parse: {exc}") from None
    if root.tag != "robot":
        raise err(path, f"root element <{root.tag}>, expected <robot>")
    if drop_links:  # the links, and every joint whose child (or parent) is one of them
        drop = set(drop_links)
        missing = sorted(drop - {lk.get("name") for lk in root.findall("link")})
        if missing:
            raise err(path, f"links to drop not in the file: {', '.join(missing)}")
        for link in list(root.findall("link")):
            if link.get("name") in drop:
                root.remove(link)
        gone = [j for j in root.findall("joint")
                if {el.get("link") for el in (j.find("child"), j.find("parent")) if el is not None} & drop]
        for joint in gone:
            root.remove(joint)
        report.append(f"dropped {len(drop)} link(s) with their {len(gone)} joint(s): {', '.join(sorted(drop))}")
    limits = urdf_limits(root, path)
    mimics = mimic_joints(root)
    dropped: dict[str, int] = {}
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for el in list(link.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                fn = mesh.get("filename", "")
                full = resolve_urdf_path(fn, path)
                if full.suffix.lower() not in READABLE_MESHES:
                    link.remove(el)
                    key = f"{kind} {full.suffix.lower() or '(no extension)'}"
                    dropped[key] = dropped.get(key, 0) + 1
                    continue
                if not full.is_file():
                    raise err(path, f"link '{link.get('name')}' {kind} mesh '{fn}': file not found")
                mesh.set("filename", str(full.resolve()))
    for key, count in sorted(dropped.items()):
        report.append(f"dropped {count} {key.split()[0]} mesh(es) MuJoCo cannot read ({key.split()[1]})")
    empty = []
    for joint in root.findall("joint"):
        lim = joint.find("limit")
        if joint.get("type") == "revolute" and lim is not None and \
                float(lim.get("lower", 0)) >= float(lim.get("upper", 0)):  # numbers: checked by _urdf_limits
            joint.set("type", "continuous")  # MuJoCo ignores such a range too (with a warning)
            empty.append(joint.get("name"))
    if empty:
        report.append("revolute joint(s) with lower >= upper made unlimited: " + ", ".join(empty))
    mimic = []
    for joint in root.findall("joint"):
        m = joint.find("mimic")
        if m is not None:
            joint.remove(m)
            mimic.append(f"{joint.get('name')} (mimics {m.get('joint')})")
    if mimic:
        report.append("removed <mimic> couplings: " + ", ".join(mimic))
    ext = root.find("mujoco")
    if ext is None:
        ext = ET.SubElement(root, "mujoco")
    comp = ext.find("compiler")
    if comp is None:
        comp = ET.SubElement(ext, "compiler")
    comp.attrib.update(strippath="false", discardvisual="false", fusestatic="false",
                       balanceinertia="false", angle="radian")
    return ET.tostring(root, encoding="unicode"), limits, mimics
