"""Model picker: the built-in presets plus TOML model files uploaded by the user.

An upload is data only: its bytes are size-checked, decoded as UTF-8 and parsed by
:func:`flutterlab.models.loads_model` (TOML; nothing in it is executed).  A bad file leaves
the current model in place and puts the engine's message (which names the offending key) in
:attr:`ModelPicker.error`.
"""

from __future__ import annotations

import html

import param

from . import _escape as _esc

from .. import FlutterlabError, get_model, list_presets
from ..models import loads_model

__all__ = ["ModelPicker", "DEFAULT_MODEL", "MAX_MODEL_BYTES", "describe_system"]

DEFAULT_MODEL = "rig-cfg1-lee"
MAX_MODEL_BYTES = 256 * 1024  # a model file is a few kB; anything larger is refused unread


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
    def load_bytes(self, data: bytes | str | None, filename: str | None = None) -> bool:
        """Validate an uploaded model file; on success add it to the choices and select it."""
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
        try:
            system = loads_model(text, source=label)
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
            upload = pn.widgets.FileInput(accept=".toml", sizing_mode="stretch_width")

            def on_upload(event):
                if event.new is not None:
                    self.load_bytes(event.new, upload.filename)

            upload.param.watch(on_upload, "value")
            alert = pn.pane.Alert(html.escape(self.error), alert_type="danger", visible=bool(self.error),
                                  sizing_mode="stretch_width", css_classes=["model-error"])

            def on_error(event):
                alert.object = html.escape(event.new)
                alert.visible = bool(event.new)

            self.param.watch(on_error, "error")
            info = pn.pane.Markdown(_esc.bound_markdown(self.param.info), sizing_mode="stretch_width",
                                    styles={"font-size": "12px"}, css_classes=["model-info"])
            self._widgets = pn.Column(select, info, pn.pane.Markdown("or upload a TOML model file (data only, "
                                                                     f"up to {self.max_bytes // 1024} kB):",
                                                                     styles={"font-size": "12px"}, margin=(0, 10)),
                                      upload, alert, sizing_mode="stretch_width")
            self._upload = upload
        return self._widgets


def describe_system(system) -> str:
    """One line about a model: name, DoFs, nonlinear DoFs and parameter values (Markdown, escaped)."""
    return html.escape(_describe(system), quote=False)


def _describe(system) -> str:
    nl = ", ".join(f"{k} = {v:g}" for k, v in system.nonlinear_parameters.items())
    return (f"**{system.name}**: DoFs {', '.join(system.dofs)}; nonlinear on "
            f"{', '.join(system.nonlinear_dofs) or 'none'}" + (f" ({nl})" if nl else ""))
