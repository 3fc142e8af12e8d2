"""The result of a simulation: a dataclass that knows its time grid, states, torques and forces."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .._io import atomic_write
from .._validate import Any_, Bool, Int, List, Nullable, Num, Obj, SchemaFault, Str, Vec, check, parse_json
from ..exceptions import SofttipError
from ..physics.surface import SURFACE_KINDS

__all__ = ["Rollout", "ARRAY_FIELDS", "FORMAT", "MAX_UNPACKED_BYTES"]

FORMAT = 2
"""Version of the ``.npz`` layout (2: forces split along the true surface, wrist sensor, cone ratio)."""
MAX_ROLLOUT_FILE_BYTES = 1024**3
"""Largest rollout file read [bytes]."""
MAX_UNPACKED_BYTES = 2 * 1024**3
"""Most memory a rollout file may unpack to [bytes]; a paper rollout is about 3 MB."""
MAX_MEMBERS = 4096
"""Most arrays in a rollout file."""

ARRAY_FIELDS = (
    "t", "q", "v", "tau", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "lam", "wrench", "contact", "slip",
    "cone_ratio", "o4", "o5", "op", "f_n_des", "f_t_des", "kinetic", "potential", "elastic",
)


@dataclass
class Rollout:
    """A simulated trajectory on the grid ``t`` (N samples).

    Forces are those of the sample instant under the torque applied from it on.
    """

    t: np.ndarray  # [s] (N,)
    q: np.ndarray  # [rad] (N, nq)
    v: np.ndarray  # [rad/s] (N, nv)
    tau: np.ndarray  # [N·m] (N, nv) applied torque (zero-order hold until the next sample)
    p: np.ndarray  # [m] penetration r - d
    theta_p: np.ndarray  # [rad] contact angle
    f_n: np.ndarray  # [N] normal part N of the whole contact force along the true surface normal
    f_t: np.ndarray  # [N] tangential part T of the whole contact force along the true t1
    f_t2: np.ndarray  # [N] tangential part along the true t2 (zero for the planar arm)
    f_c: np.ndarray  # [N] the contact law's force magnitude (eq. 2 for the seed law)
    lam: np.ndarray  # [N] (N, 2) rolling multiplier (or friction) along t1, t2: T minus the law's tangential part
    wrench: np.ndarray  # [N, N·m] (N, 6) the wrist sensor's reading (tip frame) as the controller got it
    contact: np.ndarray  # [bool] p > 0
    slip: np.ndarray  # [bool] the tip slides (Coulomb) instead of rolling
    cone_ratio: np.ndarray  # [-] |T| / (mu N): <= 1 while Coulomb's law holds (nan out of contact)
    o4: np.ndarray  # [m] (N, 3) tip centre
    o5: np.ndarray  # [m] (N, 3) point of maximum penetration depth
    op: np.ndarray  # [m] (N, 3) where the tip axis meets the plane
    f_n_des: np.ndarray  # [N] the controller's normal-force set-point (nan if none)
    f_t_des: np.ndarray  # [N] the controller's tangent-force set-point (nan if none)
    kinetic: np.ndarray  # [J]
    potential: np.ndarray  # [J] gravitational
    elastic: np.ndarray  # [J] elastic potential of the energy law (nan for the seed law)
    internals: dict[str, np.ndarray] = field(default_factory=dict)  # the controller's logged signals
    success: bool = True
    message: str = ""
    meta: dict = field(default_factory=dict)  # parameters and names (JSON-serialisable)

    @property
    def duration(self) -> float:
        """Simulated time span [s]."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def energy(self) -> np.ndarray:
        """Kinetic + gravitational + elastic energy [J] (elastic counted as 0 when nan)."""
        return self.kinetic + self.potential + np.nan_to_num(self.elastic)

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        m = self.meta if isinstance(self.meta, dict) else {}
        robot = m.get("robot") or (Path(m["urdf"]).stem if m.get("urdf") else "?")
        touched = f"{100 * float(np.mean(self.contact)):.0f} % in contact" if len(self) else "empty"
        return (f"Rollout({robot}, {m.get('controller', '?')}, {len(self)} samples over {self.duration:.3g} s, "
                f"nq={self.q.shape[1] if self.q.ndim == 2 else '?'}, {touched}, "
                f"{'success' if self.success else 'failed: ' + self.message[:60]})")

    def _repr_html_(self) -> str:
        """A notebook's view: the summary table and an inline replay (softtip_viz.notebook).

        The library does not import softtip_viz (docs/architecture.md): the view is found through the
        ``softtip_pin.html`` entry point that softtip-pin's distribution declares; without it (or when it
        fails) the one-line summary is shown, with the reason.
        """
        import html
        from importlib.metadata import entry_points

        why = "softtip_viz is not installed"
        for ep in entry_points(group="softtip_pin.html", name="rollout"):
            try:
                return ep.load()(self)
            except Exception as e:  # noqa: BLE001 - a notebook cell shows the rollout whatever happens
                why = f"the inline view failed: {type(e).__name__}: {e}"
        return f"<pre>{html.escape(repr(self))}</pre><p><small>({html.escape(why)})</small></p>"

    def truncated(self, n: int) -> Rollout:
        """The first ``n`` samples."""
        kw = {f: getattr(self, f)[:n] for f in ARRAY_FIELDS}
        return Rollout(**kw, internals={k: v[:n] for k, v in self.internals.items()},
                       success=self.success, message=self.message, meta=dict(self.meta))

    def save(self, path: str | Path) -> Path:
        """Write the rollout to ``path`` (``.npz``) atomically: temporary file, then rename."""
        path = Path(path)
        arrays = {f: np.asarray(getattr(self, f)) for f in ARRAY_FIELDS}
        arrays.update({f"internal__{k}": np.asarray(v) for k, v in self.internals.items()})
        header = {"success": self.success, "message": self.message, "meta": self.meta, "format": FORMAT}
        arrays["header_json"] = np.array(json.dumps(header, default=_jsonable))

        def write(tmp: Path) -> None:
            # np.savez's layout (one .npy a member), stored: measured on a 10 s rollout, 6 ms and 5.6 MB
            # against 77 ms and 2.5 MB at zlib level 1, whose cost per simulated second was twice the
            # simulation's (`softtip run`'s marginal speed, docs/performance.md); --log-every thins a long run
            with open(tmp, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as z:
                for name, arr in arrays.items():
                    with z.open(name + ".npy", "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, arr, allow_pickle=False)

        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | Path) -> Rollout:
        """Read a rollout written by :meth:`save`; a damaged or hostile file is refused with one sentence.

        Refused before anything large is allocated: a file that is not regular (a FIFO, /proc),
        over :data:`MAX_ROLLOUT_FILE_BYTES`, not a zip of ``.npy`` arrays, or whose arrays would
        unpack to more than :data:`MAX_UNPACKED_BYTES` (each array's header is read first, so a
        4 MB file that unpacks to 4 GB is refused in milliseconds); then a truncated or bit-flipped
        member (CRC), an object array, a missing field of :data:`ARRAY_FIELDS`, a field not of its
        type (float64; ``contact``, ``slip``: bool) or shape (one row per sample of ``t``, fixed widths),
        an array that is not a rollout's, or a header that fails :data:`HEADER_SCHEMA` (read whole under
        the bounds of :func:`softtip_pin._validate.parse_json`: size, depth, values, every nested text).
        The message names the first field that fails.
        """
        import io
        import zipfile
        import zlib

        from .._io import read_regular_file

        path = Path(path)

        def refuse(fault: str) -> SofttipError:
            return SofttipError(f"{path}: {fault}")

        def damaged(detail: str) -> SofttipError:
            return refuse(f"not a softtip rollout file, or a damaged one ({detail}); run softtip run again "
                          "to rewrite it")

        data = read_regular_file(path, MAX_ROLLOUT_FILE_BYTES, refuse, "a rollout.npz written by softtip run",
                                 " for a rollout")
        arrays: dict[str, np.ndarray] = {}
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                infos = zf.infolist()
                if len(infos) > MAX_MEMBERS:
                    raise damaged(f"{len(infos)} members")
                budget = MAX_UNPACKED_BYTES
                for info in infos:
                    if not info.filename.endswith(".npy") or info.file_size > budget:
                        raise damaged(f"member {info.filename[:60]!r} of {info.file_size} bytes")
                    with zf.open(info) as fh:
                        version = np.lib.format.read_magic(fh)
                        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                       else np.lib.format.read_array_header_2_0)
                        shape, _, dtype = read_header(fh)
                        if dtype.hasobject:
                            raise damaged(f"{info.filename[:60]!r} holds Python objects")
                        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
                        if nbytes > budget or nbytes > info.file_size:
                            raise damaged(f"{info.filename[:60]!r} claims {nbytes} bytes")
                        if info.filename == "header_json.npy" and (dtype.kind != "U" or shape != () or
                                                                   dtype.itemsize > 4 * MAX_HEADER_CHARS):
                            raise damaged(f"its header is {dtype.itemsize // 4} characters of {dtype}, not one text "
                                          f"of at most {MAX_HEADER_CHARS}")
                        budget -= nbytes
                    with zf.open(info) as fh:  # read_array after the checks: the CRC is checked at its end
                        arrays[info.filename[:-4]] = np.lib.format.read_array(fh, allow_pickle=False)
        except SofttipError:
            raise
        except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError,
                TypeError, KeyError, IndexError, OverflowError, NotImplementedError, RuntimeError,
                UnicodeDecodeError, SyntaxError) as e:
            raise damaged(f"{type(e).__name__}: {str(e)[:120]}") from None
        if "header_json" not in arrays:
            raise damaged("no header")
        try:
            header = parse_json(str(arrays["header_json"][()]), MAX_HEADER_CHARS, max_text=MAX_META_TEXT)
            if isinstance(header, dict) and header.get("format") != FORMAT:
                raise SofttipError(f"{path}: a rollout of format {header.get('format')!r:.40}, this softtip-pin "
                                   f"reads format {FORMAT}; re-run the simulation to write it anew")
            check(header, HEADER_SCHEMA, "header")
        except SchemaFault as e:
            where = e.where.removeprefix("header.") if e.where != "header" else ""
            raise damaged(f"{where or 'its header'} {e.what}") from None
        success, message, meta = header["success"], header["message"], header["meta"]
        missing = [f for f in ARRAY_FIELDS if f not in arrays]
        if missing:
            raise damaged(f"missing {', '.join(missing[:5])}")
        t = arrays[ARRAY_FIELDS[0]]
        if t.ndim != 1 or t.dtype != np.float64 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise damaged(f"'{ARRAY_FIELDS[0]}' is not a finite, non-decreasing float64 time grid")
        internals = {k[len("internal__"):]: v for k, v in arrays.items() if k.startswith("internal__")}
        unknown = [k for k in arrays if k not in ARRAY_FIELDS and k != "header_json" and not k.startswith("internal__")]
        if unknown:
            raise damaged(f"an array {unknown[0][:60]!r} that is not a rollout's")
        _check_arrays(arrays, internals, damaged)
        _check_content(arrays, meta, damaged)
        kw = {f: arrays[f] for f in ARRAY_FIELDS}
        return cls(**kw, internals=internals, success=success, message=message, meta=meta)

    def equals(self, other: Rollout) -> bool:
        """True when every array, internal signal and header field is identical."""
        same = all(np.array_equal(getattr(self, f), getattr(other, f), equal_nan=True)
                   for f in ARRAY_FIELDS if f not in ("contact", "slip"))
        same &= all(np.array_equal(getattr(self, f), getattr(other, f)) for f in ("contact", "slip"))
        same &= self.internals.keys() == other.internals.keys() and all(
            np.array_equal(v, other.internals[k], equal_nan=True) for k, v in self.internals.items())
        return bool(same and self.success == other.success and self.message == other.message
                    and _normalised(self.meta) == _normalised(other.meta))


MAX_TIME = 1e6
"""Latest time a rollout file may hold [s] (simulate() runs at most 1e5 s)."""
MAX_META_TEXT = 100_000
"""Longest text a rollout's header may hold in one field [characters] (a controller's name, a URDF path)."""
MAX_HEADER_CHARS = 2_000_000
"""Longest header a rollout file may hold [characters]; a paper run's is about 5 000."""

_POS = Num(0.0, low_open=True)
_NONNEG = Num(0.0)
_VEC3 = Vec(3)
_AXIS = Vec(3, nonzero=True)
_NAME = Str(256)
_TIP = Obj({"radius": _POS, "young_modulus": _POS, "damping": _NONNEG, "friction": _NONNEG, "law": Str(64),
            "axis": _AXIS})


def _surface_kind(d: dict):
    """A curved kind's own fields (another kind's are checked by ``Surface.from_description`` in _check_content)."""
    kind = d.get("kind", "plane")
    if kind not in ("sphere", "cylinder"):
        return None
    return Obj({"center": _VEC3, "radius": _POS, "inside": Bool(), **({"axis": _AXIS} if kind == "cylinder" else {})},
               required=("center", "radius", *(("axis",) if kind == "cylinder" else ())))


_SURFACE = Obj({"kind": Str(16, SURFACE_KINDS), "point": _VEC3, "normal": _AXIS,
                "bend_axis": _AXIS}, when=_surface_kind)
_STEP = List(Num(finite=False), max_items=3, min_items=3)
_SETPOINTS = Obj({"f_n": Num(), "f_t": Num(), "ramp": _NONNEG, "steps": List(_STEP, 10_000),
                  "approach_speed": Num(finite=False), "slide_speed": Num(finite=False),
                  "slide_start": Num(finite=False), "slide_period": Num(finite=False)})
_SCENARIO = Obj({"name": _NAME, "description": Str(MAX_META_TEXT), "robot": Nullable(_NAME),
                 "urdf": Nullable(Str(4096)), "tip_frame": Nullable(_NAME), "tip": _TIP, "surface_shape": _NAME,
                 "nominal": Obj({"radius": _POS, "young_modulus": _POS, "normal": _AXIS, "axis": _AXIS,
                                 "bend_axis": _AXIS}),
                 "setpoints": _SETPOINTS, "mifrenn": Obj(), "gains": Obj(), "sensor": Obj(), "extras": Obj(),
                 "duration": _NONNEG, "dt": _POS, "control_period": _POS})
META_SCHEMA = Obj({
    "urdf": Nullable(Str(4096)), "tip_frame": _NAME, "joint_names": List(_NAME, 1024), "tip": _TIP,
    "surface": _SURFACE, "dt": _POS, "integrator": Str(64), "control_period": _POS, "sensor": Obj(),
    "controller": Str(1000), "scenario": _SCENARIO, "notes": List(Str(10_000), 1000), "robot": Nullable(_NAME),
    "changed": List(Str(1000), 1000), "backend": Str(64), "controller_compiled": Bool(),
    "extra_pieces": Int(0), "wall_time": Num(finite=False), "loop_time": Num(finite=False),
    "real_time_factor": Num(finite=False),
})
"""What a rollout's ``meta`` may hold: every field softtip reads, typed and bounded (others: bounded only)."""
HEADER_SCHEMA = Obj({"success": Bool(), "message": Str(MAX_META_TEXT), "meta": META_SCHEMA, "format": Any_()},
                    required=("success", "message", "meta"))

BOOL_FIELDS = ("contact", "slip")
WIDTHS = {"lam": 2, "wrench": 6, "o4": 3, "o5": 3, "op": 3}
"""Columns of the 2-D fields of fixed width (q, v, tau: the robot's; the rest are one value a sample)."""


def _check_arrays(arrays: dict, internals: dict, damaged) -> None:
    """Every array's type and shape: float64 (contact, slip: bool), one row per sample of ``t``, fixed widths."""
    n = arrays["t"].shape[0]
    for name in ARRAY_FIELDS:
        arr = arrays[name]
        want = "bool" if name in BOOL_FIELDS else "float64"
        if arr.dtype != np.dtype(want):
            raise damaged(f"'{name}' is {arr.dtype}, not {want}")
        ndim = 2 if name in ("q", "v", "tau") or name in WIDTHS else 1
        if arr.ndim != ndim or arr.shape[0] != n or (name in WIDTHS and arr.shape[1] != WIDTHS[name]):
            cols = f" of {WIDTHS[name]} columns" if name in WIDTHS else ""
            raise damaged(f"'{name}' has shape {arr.shape}, not {ndim}-D{cols} with one row per sample of {n}")
    for name, arr in internals.items():
        if arr.dtype.kind not in "biuf" or arr.ndim not in (1, 2) or arr.shape[0] != n:
            raise damaged(f"'{name[:60]}' has shape {arr.shape} and type {arr.dtype}, not one numeric row "
                          f"per sample of {n}")


def _check_content(arrays: dict, meta: dict, damaged) -> None:
    """What a rollout file must hold beyond its shapes.

    Times a simulation can have, finite q and v, q/v/tau widths of one robot, as many joint names as
    velocities, and a surface the physics can build.
    """
    t = arrays["t"]
    if len(t) == 0:
        raise damaged("no samples")
    if t[0] < 0.0 or t[-1] > MAX_TIME:
        raise damaged(f"times from {t[0]:.3g} s to {t[-1]:.3g} s, outside [0, {MAX_TIME:g}] s")
    q, v, tau = arrays["q"], arrays["v"], arrays["tau"]
    if v.shape[1] != tau.shape[1] or not v.shape[1] <= q.shape[1] <= 2 * v.shape[1] + 1:
        raise damaged(f"q, v and tau of {q.shape[1:]}, {v.shape[1:]} and {tau.shape[1:]} columns do not describe "
                      "one robot")
    if not (np.isfinite(q).all() and np.isfinite(v).all()):
        raise damaged("q or v is not finite (NaN or inf)")
    names = meta.get("joint_names")
    if names is not None and len(names) != v.shape[1]:
        raise damaged(f"meta.joint_names has {len(names)} names for {v.shape[1]} joint velocities")
    for key in ("surface",):
        if key in meta:
            from ..physics.surface import Surface

            try:
                Surface.from_description(meta[key])
            except (ValueError, TypeError, KeyError, ArithmeticError) as e:  # SofttipError/ParameterError too
                raise damaged(f"meta.{key} is not a surface ({str(e)[:120]})") from None


def _normalised(meta: dict) -> dict:
    return json.loads(json.dumps(meta, default=_jsonable))


def init_fields(x) -> dict:
    """A dataclass's constructor fields as a dict (shallow: ``dataclasses.asdict`` without its deep copy)."""
    return {f.name: getattr(x, f.name) for f in fields(x) if f.init}


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if hasattr(x, "__dataclass_fields__"):
        return init_fields(x)
    return str(x)
