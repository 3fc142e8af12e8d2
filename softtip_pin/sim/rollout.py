"""The result of a simulation: a dataclass that knows its time grid, states, torques and forces."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .._io import atomic_write
from ..exceptions import SofttipError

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
        member (CRC), an object array, a missing field of :data:`ARRAY_FIELDS`, a field that is
        not numeric, not 1-D or 2-D, or not one row per sample of ``t``, or a damaged header.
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
                        budget -= nbytes
                    with zf.open(info) as fh:  # read_array after the checks: the CRC is checked at its end
                        arrays[info.filename[:-4]] = np.lib.format.read_array(fh, allow_pickle=False)
        except SofttipError:
            raise
        except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError,
                TypeError, KeyError, IndexError, OverflowError, NotImplementedError, RuntimeError,
                UnicodeDecodeError, SyntaxError) as e:
            raise damaged(f"{type(e).__name__}: {str(e)[:120]}") from None
        try:
            header = json.loads(str(arrays["header_json"][()]))
            if not isinstance(header, dict) or not isinstance(header.get("meta"), dict):
                raise ValueError("header")
            success, message, meta = header["success"], header["message"], header["meta"]
            if not isinstance(success, bool) or not isinstance(message, str):
                raise ValueError("header")
        except (KeyError, ValueError, TypeError, IndexError, RecursionError):
            raise damaged("no valid header") from None
        if header.get("format") != FORMAT:
            raise SofttipError(f"{path}: a rollout of format {header.get('format')!r:.40}, this softtip-pin reads "
                               f"format {FORMAT}; re-run the simulation to write it anew")
        missing = [f for f in ARRAY_FIELDS if f not in arrays]
        if missing:
            raise damaged(f"missing {', '.join(missing[:5])}")
        t = arrays[ARRAY_FIELDS[0]]
        if t.ndim != 1 or t.dtype.kind != "f" or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise damaged(f"'{ARRAY_FIELDS[0]}' is not a finite, non-decreasing time grid")
        internals = {k[len("internal__"):]: v for k, v in arrays.items() if k.startswith("internal__")}
        for name, arr in [*((f, arrays[f]) for f in ARRAY_FIELDS), *internals.items()]:
            if arr.dtype.kind not in "biuf" or arr.ndim not in (1, 2) or arr.shape[0] != t.shape[0]:
                raise damaged(f"'{name[:60]}' has shape {arr.shape} and type {arr.dtype}, not one numeric row "
                              f"per sample of {t.shape[0]}")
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


def _check_content(arrays: dict, meta: dict, damaged) -> None:
    """What a rollout file must hold beyond its shapes.

    Float64 states, finite q and v, times a simulation can have, q/v/tau widths of one robot, and a header
    whose fields have their types.
    """
    t = arrays["t"]
    if len(t) == 0:
        raise damaged("no samples")
    if t[0] < 0.0 or t[-1] > MAX_TIME:
        raise damaged(f"times from {t[0]:.3g} s to {t[-1]:.3g} s, outside [0, {MAX_TIME:g}] s")
    for name in ("t", "q", "v", "tau", "p", "f_n", "f_t", "wrench"):
        if name in arrays and arrays[name].dtype != np.float64:
            raise damaged(f"'{name}' is {arrays[name].dtype}, not float64")
    q, v, tau = arrays["q"], arrays["v"], arrays["tau"]
    if q.ndim != 2 or v.ndim != 2 or tau.ndim != 2 or v.shape[1] != tau.shape[1] or not \
            v.shape[1] <= q.shape[1] <= 2 * v.shape[1] + 1:
        raise damaged(f"q, v and tau of {q.shape[1:]}, {v.shape[1:]} and {tau.shape[1:]} columns do not describe "
                      "one robot")
    if not (np.isfinite(q).all() and np.isfinite(v).all()):
        raise damaged("q or v is not finite (NaN or inf)")
    for key in ("surface", "tip", "sensor", "scenario"):
        if key in meta and not isinstance(meta[key], dict):
            raise damaged(f"meta '{key}' is a {type(meta[key]).__name__}, not a description")
    for key, val in meta.items():
        if isinstance(val, str) and len(val) > MAX_META_TEXT:
            raise damaged(f"meta '{str(key)[:40]}' is {len(val)} characters long, over {MAX_META_TEXT}")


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
