"""Model picker: the built-in presets plus TOML model files uploaded by the user.

An upload is data only: its bytes are size-checked, decoded as UTF-8 and parsed by
:func:`flutterlab.models.loads_model` (TOML; nothing in it is executed).  A bad file leaves
the current model in place and puts the engine's message (which names the offending key) in
:attr:`ModelPicker.error`.

A tabulated model (``[tabulated]``, e.g. the shipped 50-mode ``example:goland-modal``) references
its tables by file name: upload the TOML together with those NPZ/CSV files (one multi-file
selection).  Every reference must be a bare file name among the uploaded files (never a path on
the server); table files are bounded in size, an NPZ also in member count and uncompressed size
(checked from the zip directory before anything is read), and pickles are never loaded.
"""

from __future__ import annotations

import io
import math
import re
import shutil
import tempfile
import tomllib
import zipfile
from pathlib import Path

import param

from . import _escape as _esc

from .. import FlutterlabError, get_model, list_presets
from ..models import loads_model

__all__ = ["default_speed_range", "ModelPicker", "DEFAULT_MODEL", "MAX_MODEL_BYTES", "describe_system"]

DEFAULT_MODEL = "rig-cfg1-lee"
MAX_MODEL_BYTES = 256 * 1024  # a model file is a few kB; anything larger is refused unread
MAX_TABLE_BYTES = 8 * 1024 ** 2  # one uploaded table file (the 50-mode Goland NPZ is 0.3 MB)
MAX_TABLES_BYTES = 16 * 1024 ** 2  # all table files of one upload
MAX_NPZ_MEMBERS = 16  # arrays in one NPZ (M, D, K, k, Q, ...)
MAX_NPZ_UNPACKED = 64 * 1024 ** 2  # uncompressed NPZ contents (a zip bomb is refused from its directory)
MAX_TABLE_FILES = 64  # table files of one upload (one CSV per reduced frequency at most)
_TABLE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,120}\.(npz|csv)$")


class ModelPicker(param.Parameterized):
    """Choose a model: ``model`` is a preset name or ``"upload: <name>"`` of an uploaded file.

    ``system`` always holds a valid :class:`flutterlab.models.System`; ``error`` the message of
    the last failed upload (empty when the last action succeeded), ``info`` a one-line
    description of the chosen model.
    """

    model = param.Selector(default=DEFAULT_MODEL, objects=[DEFAULT_MODEL], doc="preset or uploaded model")
    system = param.Parameter(default=None, doc="the chosen System (read only)")
    error = param.String(default="", doc="message of the last failed upload")
    info = param.String(default="")
    max_bytes = param.Integer(default=MAX_MODEL_BYTES, bounds=(1, None), doc="largest accepted upload")

    def __init__(self, **params):
        model = params.pop("model", DEFAULT_MODEL)
        super().__init__(**params)
        self._uploaded: dict[str, object] = {}
        from ..models.examples import EXAMPLES

        presets = list_presets() + [f"example:{e}" for e in EXAMPLES]  # and the shipped model files
        self.param.model.objects = presets
        if model not in presets:
            raise FlutterlabError(f"unknown preset {model!r}; choose one of {', '.join(presets)}")
        self.model = model
        self._load_selected()
        self._widgets = None

    @param.depends("model", watch=True)
    def _load_selected(self):
        name = self.model
        try:
            system = self._uploaded[name] if name in self._uploaded else get_model(name)
        except FlutterlabError as exc:  # pragma: no cover - presets always load
            self.error = str(exc)
            return
        self.error = ""
        self.info = describe_system(system)
        self.system = system

    # ------------------------------------------------------------- uploads
    def load_upload(self, values, filenames) -> bool:
        """A FileInput's value(s) and file name(s): one TOML model file, plus the table files it names."""
        if values is None:
            return False
        if not isinstance(values, (list, tuple)):
            values, filenames = [values], [filenames]
        filenames = list(filenames or [None] * len(values))
        return self.load_files(dict(zip([f or f"file{j + 1}" for j, f in enumerate(filenames)], values)))

    def load_files(self, files: dict) -> bool:
        """``{file name: bytes}``: one ``.toml`` model file and the NPZ/CSV table files it references."""
        tomls = [n for n in files if not _TABLE_NAME.match(Path(str(n)).name)]
        tables = {n: files[n] for n in files if n not in tomls}
        if len(tomls) != 1:
            shown = ", ".join(str(n)[:60] for n in tomls) or "none"  # (the alert escapes it)
            self.error = (f"upload one TOML model file (and the .npz/.csv tables it names); got {len(tomls)} "
                          f"other files: {shown}")
            return False
        if len(tables) > MAX_TABLE_FILES:
            self.error = f"{len(tables)} table files, more than the limit of {MAX_TABLE_FILES}"
            return False
        total = 0
        for n, data in tables.items():
            data = b"" if data is None else data
            total += len(data)
            if len(data) > MAX_TABLE_BYTES:
                self.error = (f"{n}: table file is {len(data) / 1024 ** 2:.1f} MB, larger than the limit of "
                              f"{MAX_TABLE_BYTES / 1024 ** 2:.0f} MB")
                return False
            if n.lower().endswith(".npz"):
                msg = _check_npz(data)
                if msg:
                    self.error = f"{n}: {msg}"
                    return False
        if total > MAX_TABLES_BYTES:
            self.error = (f"table files of {total / 1024 ** 2:.1f} MB together, more than the limit of "
                          f"{MAX_TABLES_BYTES / 1024 ** 2:.0f} MB")
            return False
        return self.load_bytes(files[tomls[0]], str(tomls[0]), tables=tables)

    def load_bytes(self, data: bytes | str | None, filename: str | None = None, tables: dict | None = None) -> bool:
        """Validate an uploaded model file; on success add it to the choices and select it.

        ``tables``: ``{file name: bytes}`` of the table files a ``[tabulated]`` model references
        (already size-checked by :meth:`load_files`).
        """
        label = filename or "model.toml"
        if data is None:
            return False
        if isinstance(data, str):
            data = data.encode("utf-8")
        if len(data) > self.max_bytes:
            self.error = (f"{label}: file is {len(data) / 1024:.0f} kB, larger than the limit of "
                          f"{self.max_bytes / 1024:.0f} kB for a model file")
            return False
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            self.error = f"{label}: not a UTF-8 text file (byte {exc.start})"
            return False
        tmp = None
        try:
            refs = _table_references(text, label)
            missing = [r for r in refs if r not in (tables or {})]
            if missing:
                raise FlutterlabError(f"{label}: the model's tables {', '.join(missing)} were not uploaded: select "
                                      f"the TOML together with its table files")
            if refs:
                tmp = Path(tempfile.mkdtemp(prefix="flutterlab-upload-"))  # private (0700), removed below
                for r in refs:
                    (tmp / r).write_bytes(tables[r])
            system = loads_model(text, source=label, base_dir=tmp)
            from .. import limits  # cost bounded before any work, with the app's strict limits

            limits.check_system(system, limits=limits.APP, how=limits.APP_HOW)
        except FlutterlabError as exc:
            msg = str(exc)
            self.error = msg if msg.startswith(label) else f"{label}: {msg}"
            return False
        except RecursionError:
            self.error = f"{label}: nested too deeply to be a model file"
            return False
        except Exception as exc:  # any other parser failure is still just bad input
            self.error = f"{label}: cannot read the model ({type(exc).__name__}: {exc})"
            return False
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)  # the tables are read into memory by then
        key = f"upload: {system.name or label}"
        self._uploaded[key] = system
        objs = list(self.param.model.objects)
        if key not in objs:
            self.param.model.objects = objs + [key]
        self.error = ""
        if self.model == key:
            self._load_selected()
        else:
            self.model = key
        return True

    # ------------------------------------------------------------- widgets
    def widgets(self):
        import panel as pn

        if self._widgets is None:
            select = pn.widgets.Select.from_param(self.param.model, label="Model", sizing_mode="stretch_width")
            upload = pn.widgets.FileInput(accept=".toml,.npz,.csv", multiple=True, sizing_mode="stretch_width")

            def on_upload(event):
                if event.new is not None:
                    self.load_upload(event.new, upload.filename)

            upload.param.watch(on_upload, "value")
            alert = _esc.error_alert(self, sizing_mode="stretch_width", css_classes=["model-error"])
            info = pn.pane.Markdown(self.param.info, sizing_mode="stretch_width",  # escaped by describe_system
                                    styles={"font-size": "12px"}, css_classes=["model-info"])
            self._widgets = pn.Column(select, info, pn.pane.Markdown("or upload a TOML model file (data only, "
                                                                     f"up to {self.max_bytes // 1024} kB; select "
                                                                     "its .npz/.csv tables with it):",
                                                                     styles={"font-size": "12px"}, margin=(0, 10)),
                                      upload, alert, sizing_mode="stretch_width")
            self._upload = upload
        return self._widgets


def _check_npz(data: bytes) -> str:
    """Why an uploaded NPZ is refused ("" when it is acceptable), from its zip directory only."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, ValueError, OSError) as exc:
        return f"not an NPZ (zip) file: {exc}"
    if len(infos) > MAX_NPZ_MEMBERS:
        return f"{len(infos)} arrays, more than the limit of {MAX_NPZ_MEMBERS}"
    unpacked = sum(i.file_size for i in infos)
    if unpacked > MAX_NPZ_UNPACKED:
        return (f"{unpacked / 1024 ** 2:.0f} MB uncompressed, more than the limit of "
                f"{MAX_NPZ_UNPACKED / 1024 ** 2:.0f} MB")
    if any(not i.filename.endswith(".npy") or "/" in i.filename for i in infos):
        return "holds members that are not arrays (.npy)"
    return ""


def _table_references(text: str, label: str) -> list[str]:
    """File names of a ``[tabulated]`` model's tables; each must be a bare NPZ/CSV name (no path)."""
    if "tabulated" not in text:
        return []
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError):
        return []  # loads_model reports it, naming the problem
    t = doc.get("tabulated")
    if not isinstance(t, dict):
        return []
    refs = [t[k] for k in ("structure", "gaf") if k in t]
    g = t.get("gaf_csv")
    refs += list(g) if isinstance(g, list) else ([g] if g is not None else [])
    out = []
    for r in refs:
        if not isinstance(r, str) or not _TABLE_NAME.match(r):
            raise FlutterlabError(f"{label}: table file {str(r)[:80]!r} must be a plain .npz/.csv file name "
                                  f"uploaded with the model (no folders or server paths)")
        if r not in out:
            out.append(r)
    return out


def describe_system(system) -> str:
    """One line about a model: name, DoFs, nonlinear DoFs and parameter values, as Markdown whose user strings
    (names) are escaped once (:func:`flutterlab.ui._escape.markdown_text`): the pane shows it as it is."""
    e = _esc.markdown_text
    nl = ", ".join(f"{e(k)} = {v:g}" for k, v in system.nonlinear_parameters.items())
    return (f"**{e(system.name)}**: DoFs {e(', '.join(system.dofs))}; nonlinear on "
            f"{e(', '.join(system.nonlinear_dofs) or 'none')}" + (f" ({nl})" if nl else ""))


def default_speed_range(system, v_top: float = 400.0):
    """A speed range holding the model's first flutter onset: (0, 1.25 V_f) rounded up to half a
    decade step, or None if there is no onset below ``v_top``.

    A model file's own speed range (``System.speed_range``, in its speed unit) is used as it is.
    """
    own = getattr(system, "speed_range", None)
    if own is not None:
        return float(own[0]), float(own[1])
    from ..linear import linear_analysis

    try:
        la = linear_analysis(system, 0.0, v_top, dv=0.5)
    except FlutterlabError:
        return None
    ons = [c.V for c in la.onsets]
    if not ons:
        return None
    vf = min(ons)
    top = 1.25 * vf
    mag = 10 ** math.floor(math.log10(top))
    return 0.0, float(math.ceil(top / (mag / 2)) * (mag / 2))
