"""The units table of a model: SI by default, or nondimensional with the reference quantities named.

A model's ``units`` mapping (``System.units``, the ``[units]`` table of a model file) holds the
unit of every DoF and aerodynamic state by name, plus these reserved keys:

``system``
    ``"SI"`` (default) or ``"nondimensional"``.
``speed``, ``time``
    Unit (SI) or definition (nondimensional, e.g. ``"U* = U / (b omega_alpha)"`` and
    ``"tau = U t / b"``) of the speed V and of time.
``reference_speed``, ``reference_time``
    Nondimensional models: what V and t are measured in (e.g. ``"b omega_alpha"``, ``"b / U"``).

:class:`Units` turns the mapping into the labels every output uses: speed, time, angular
frequency (rad per time unit) and, for SI only, frequency in Hz (a nondimensional model has no
Hz; its frequency is reported per reference time).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ParameterError

__all__ = ["Units", "RESERVED_KEYS", "SYSTEMS"]

RESERVED_KEYS = ("system", "speed", "time", "reference_speed", "reference_time")
SYSTEMS = ("SI", "nondimensional")


@dataclass(frozen=True)
class Units:
    """Units of a model's outputs.

    Attributes
    ----------
    system
        ``"SI"`` or ``"nondimensional"``.
    speed, time
        Labels of V and t (``"m/s"``, ``"s"`` in SI).
    reference_speed, reference_time
        Nondimensional models: the named references ("" in SI).
    dofs
        ``{name: unit}`` of DoFs and aerodynamic states.
    """

    system: str = "SI"
    speed: str = "m/s"
    time: str = "s"
    reference_speed: str = ""
    reference_time: str = ""
    dofs: dict = field(default_factory=dict)

    @property
    def nondimensional(self) -> bool:
        return self.system == "nondimensional"

    @property
    def angular_frequency(self) -> str:
        """Label of omega: ``rad/s`` in SI, ``rad per <time>`` otherwise."""
        return "rad/s" if not self.nondimensional else f"rad per unit of {self.time_symbol}"

    @property
    def time_symbol(self) -> str:
        return self.time.split("=")[0].strip() if self.nondimensional else self.time

    @property
    def speed_symbol(self) -> str:
        return self.speed.split("=")[0].strip() if self.nondimensional else self.speed

    @property
    def has_hz(self) -> bool:
        """Whether a frequency in Hz means anything (SI time only)."""
        return not self.nondimensional and self.time == "s"

    def speed_label(self) -> str:
        """``"V [m/s]"`` or ``"U* (nondimensional: U* = ...)"`` for axes and headers."""
        return f"V [{self.speed}]" if not self.nondimensional else f"{self.speed_symbol} (nondimensional)"

    def speed_text(self, V: float, fmt: str = ".6g") -> str:
        """A speed as words of the model's units: ``"V = 17.96 m/s"`` (SI) or ``"U* = 6.285"``."""
        if self.nondimensional:
            return f"{self.speed_symbol} = {V:{fmt}}"
        return f"V = {V:{fmt}} {self.speed}"

    def dof(self, name: str) -> str:
        return str(self.dofs.get(name, ""))

    def to_dict(self, dofs=None) -> dict:
        """JSON-able table (the ``units`` record of summary.json and ``flutter --json``).

        With ``dofs`` (the model's DoF names) ``"dofs"`` holds only theirs and ``"parameters"`` the units of the
        other names (the model's parameters); without, ``"dofs"`` holds every name's."""
        d = {"system": self.system, "speed": self.speed, "time": self.time,
             "angular_frequency": self.angular_frequency, "frequency": "Hz" if self.has_hz else None}
        if self.nondimensional:
            d["reference_speed"] = self.reference_speed
            d["reference_time"] = self.reference_time
        if dofs is None:
            d["dofs"] = dict(self.dofs)
        else:
            names = set(dofs)
            d["dofs"] = {k: v for k, v in self.dofs.items() if k in names}
            d["parameters"] = {k: v for k, v in self.dofs.items() if k not in names}
        return d

    @classmethod
    def from_mapping(cls, mapping: dict | None) -> "Units":
        """Units from a ``System.units`` mapping (reserved keys + per-DoF units)."""
        mp = dict(mapping or {})
        system = str(mp.get("system", "SI"))
        if system.lower() in ("si", "dimensional"):
            system = "SI"
        elif system.lower() in ("nondimensional", "non-dimensional", "dimensionless"):
            system = "nondimensional"
        else:
            raise ParameterError(f"units.system must be 'SI' or 'nondimensional', got {system!r}")
        dofs = {k: str(v) for k, v in mp.items() if k not in RESERVED_KEYS}
        if system == "SI":
            return cls("SI", str(mp.get("speed", "m/s")), str(mp.get("time", "s")), "", "", dofs)
        for key in ("speed", "time"):
            if not str(mp.get(key, "")).strip():
                raise ParameterError(f"a nondimensional model must name its {key} in units.{key} "
                                     f"(e.g. speed = \"U* = U / (b omega_alpha)\", time = \"tau = U t / b\")")
        return cls("nondimensional", str(mp["speed"]), str(mp["time"]), str(mp.get("reference_speed", "")),
                   str(mp.get("reference_time", "")), dofs)
