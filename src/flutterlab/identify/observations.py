"""Measured (or pseudo) LCO observations and their CSV format.

The documented format is a CSV file with a header line and one LCO per row:

``V``             wind speed, m/s (finite, > 0)
``amplitude``     zero-to-peak amplitude of the observed DoF, SI (m or rad; finite, > 0)
``stability``     ``stable`` or ``unstable`` (case-insensitive; ``1``/``0`` and ``true``/``false`` accepted)
``frequency_Hz``  optional LCO frequency in Hz (blank where not measured)

The DoF the amplitude belongs to is not in the file: the caller names it (``dof="h"``).
Other files are read as they are through a column mapping and row filters, e.g. the Bristol file
``bristol_cbc_lco_data.csv``::

    read_observations(path, dof="h", columns={"V": "wind_speed_m_s", "amplitude": "heave_amp_m"},
                      where={"config": "1", "in_8_11_subset": "1"})

``columns`` maps the canonical names above to the file's column names (canonical names not mapped
are looked up as they are; ``frequency_Hz`` also as ``freq_Hz``); ``where`` keeps the rows whose
column equals the value (string comparison after stripping blanks; several filters all apply).

Errors are :class:`~flutterlab.errors.DataFileError` naming the file and the line number (line 1 is
the header): a missing column, a row with the wrong number of fields, a non-numeric or non-finite
number, an unknown stability word, an empty selection.  Rows removed by ``where`` are not checked
beyond their field count.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFileError, ParameterError, ShapeError
from ..namevalue import parse_pairs

__all__ = ["Observations", "read_observations", "CANONICAL_COLUMNS"]

CANONICAL_COLUMNS = ("V", "amplitude", "stability", "frequency_Hz")
_ALIASES = {"frequency_Hz": ("frequency_Hz", "freq_Hz", "frequency_hz", "freq_hz")}
_STABLE_WORDS = {"stable": True, "s": True, "1": True, "true": True, "yes": True,
                 "unstable": False, "u": False, "0": False, "false": False, "no": False}


@dataclass
class Observations:
    """LCO observations of one DoF.

    Attributes
    ----------
    V : (n,) float
        Wind speeds, m/s.
    amplitude : (n,) float
        Zero-to-peak amplitudes of ``dof`` (SI: m or rad).
    stable : (n,) bool
        True for a stable LCO, False for an unstable one.
    frequency_hz : (n,) float or None
        LCO frequencies in Hz (NaN where not measured), None when the file has no frequency column.
    dof : str
        Name of the DoF the amplitude belongs to (``"h"``, ``"alpha"`` ...).
    source : str
        Where the observations came from (file path and filters, or ``"pseudo data ..."``).
    """

    V: np.ndarray
    amplitude: np.ndarray
    stable: np.ndarray
    frequency_hz: np.ndarray | None = None
    dof: str = "h"
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.V = np.asarray(self.V, dtype=float).ravel()
        self.amplitude = np.asarray(self.amplitude, dtype=float).ravel()
        self.stable = np.asarray(self.stable, dtype=bool).ravel()
        n = self.V.size
        if self.amplitude.size != n or self.stable.size != n:
            raise ShapeError(f"V, amplitude and stable must have the same length, got {n}, "
                             f"{self.amplitude.size}, {self.stable.size}")
        if n == 0:
            raise ParameterError("observations must hold at least one LCO")
        if not np.all(np.isfinite(self.V) & (self.V > 0)):
            raise ParameterError("observed speeds V must be finite and > 0")
        if not np.all(np.isfinite(self.amplitude) & (self.amplitude > 0)):
            raise ParameterError("observed amplitudes must be finite and > 0")
        if self.frequency_hz is not None:
            self.frequency_hz = np.asarray(self.frequency_hz, dtype=float).ravel()
            if self.frequency_hz.size != n:
                raise ShapeError(f"frequency_hz must have {n} entries, got {self.frequency_hz.size}")
        self.dof = str(self.dof)

    def __len__(self) -> int:
        return int(self.V.size)

    @property
    def n_stable(self) -> int:
        return int(self.stable.sum())

    @property
    def n_unstable(self) -> int:
        return int((~self.stable).sum())

    def to_table(self) -> dict:
        """Columns of the documented CSV format."""
        cols = {"V": self.V, "amplitude": self.amplitude,
                "stability": np.array(["stable" if s else "unstable" for s in self.stable], dtype=object)}
        if self.frequency_hz is not None:
            cols["frequency_Hz"] = self.frequency_hz
        return cols

    def to_csv(self, path=None) -> str:
        """Write the documented format (``V, amplitude, stability[, frequency_Hz]``); return the text."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        t = self.to_table()
        w.writerow(list(t))
        for i in range(len(self)):
            row = []
            for k, col in t.items():
                v = col[i]
                if isinstance(v, str):
                    row.append(v)
                elif not math.isfinite(float(v)):
                    row.append("")
                else:
                    row.append(repr(float(v)))
            w.writerow(row)
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text

    def to_dict(self) -> dict:
        return {"V": self.V.tolist(), "amplitude": self.amplitude.tolist(), "stable": self.stable.tolist(),
                "frequency_hz": None if self.frequency_hz is None else
                [None if not math.isfinite(f) else f for f in self.frequency_hz.tolist()],
                "dof": self.dof, "source": self.source}

    @classmethod
    def from_dict(cls, d: dict) -> "Observations":
        f = d.get("frequency_hz")
        return cls(V=d["V"], amplitude=d["amplitude"], stable=d["stable"],
                   frequency_hz=None if f is None else [np.nan if v is None else v for v in f],
                   dof=d.get("dof", "h"), source=d.get("source", ""))

    def __repr__(self) -> str:
        return (f"Observations(n={len(self)}, dof={self.dof!r}, stable={self.n_stable}, "
                f"unstable={self.n_unstable}, source={self.source!r})")


def read_observations(path, dof: str = "h", columns=None, where=None) -> Observations:
    """Read LCO observations from a CSV file (see the module docstring for the format).

    Parameters
    ----------
    path : str or Path
    dof : str
        The DoF the amplitude column belongs to.
    columns : dict or list of "NAME=COL", optional
        Canonical name -> file column (``V``, ``amplitude``, ``stability``, ``frequency_Hz``).
    where : dict or list of "COL=VALUE", optional
        Row filters, all of which must hold.

    Raises
    ------
    DataFileError
        Naming the file and line of the first problem found.
    """
    path = Path(path)
    if not path.exists():
        raise DataFileError(f"{path}: no such observation file")
    cmap = parse_pairs(columns, "--columns")
    filt = parse_pairs(where, "--where")
    unknown = [k for k in cmap if k not in CANONICAL_COLUMNS]
    if unknown:
        raise ParameterError(f"unknown observation column(s) {unknown}; the canonical names are "
                             f"{', '.join(CANONICAL_COLUMNS)}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}: not a UTF-8 text file ({exc})") from None
    rows = list(csv.reader(io.StringIO(text)))
    # drop fully blank lines but keep line numbers
    numbered = [(i + 1, r) for i, r in enumerate(rows) if any(c.strip() for c in r)]
    if not numbered:
        raise DataFileError(f"{path}: line 1: the file is empty (expected a header line)")
    hline, header = numbered[0]
    header = [h.strip() for h in header]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise DataFileError(f"{path}: line {hline}: duplicated column name(s) {dup}")
    index = {h: j for j, h in enumerate(header)}

    def col(canon, required=True):
        if canon in cmap:
            name = cmap[canon]
            if name not in index:
                raise DataFileError(f"{path}: line {hline}: column {name!r} (mapped to {canon!r}) is not in the "
                                    f"header; columns are {', '.join(header)}")
            return index[name]
        for name in _ALIASES.get(canon, (canon,)):
            if name in index:
                return index[name]
        if required:
            raise DataFileError(f"{path}: line {hline}: missing column {canon!r} (map another column with "
                                f"{canon}=COLUMN); columns are {', '.join(header)}")
        return None

    jV, jA, jS = col("V"), col("amplitude"), col("stability")
    jF = col("frequency_Hz", required=False)
    for k in filt:
        if k not in index:
            raise DataFileError(f"{path}: line {hline}: filter column {k!r} is not in the header; "
                                f"columns are {', '.join(header)}")

    V, A, S, F = [], [], [], []
    for line, r in numbered[1:]:
        if len(r) != len(header):
            raise DataFileError(f"{path}: line {line}: {len(r)} fields, expected {len(header)} (as in the header)")
        r = [c.strip() for c in r]
        if any(r[index[k]] != v for k, v in filt.items()):
            continue

        def num(j, name, positive=True, optional=False):
            s = r[j]
            if s == "" and optional:
                return float("nan")
            if s == "":
                raise DataFileError(f"{path}: line {line}: empty {name!r} (column {header[j]!r})")
            try:
                x = float(s)
            except ValueError:
                raise DataFileError(f"{path}: line {line}: {name!r} (column {header[j]!r}) is not a number: "
                                    f"{s!r}") from None
            if not math.isfinite(x):
                raise DataFileError(f"{path}: line {line}: {name!r} (column {header[j]!r}) is not finite: {s!r}")
            if positive and x <= 0:
                raise DataFileError(f"{path}: line {line}: {name!r} (column {header[j]!r}) must be > 0, got {s!r}")
            return x

        V.append(num(jV, "V"))
        A.append(num(jA, "amplitude"))
        word = r[jS].lower()
        if word not in _STABLE_WORDS:
            raise DataFileError(f"{path}: line {line}: stability (column {header[jS]!r}) must be 'stable' or "
                                f"'unstable', got {r[jS]!r}")
        S.append(_STABLE_WORDS[word])
        if jF is not None:
            F.append(num(jF, "frequency_Hz", optional=True))
    if not V:
        what = f" matching {', '.join(f'{k}={v}' for k, v in filt.items())}" if filt else ""
        raise DataFileError(f"{path}: line {numbered[-1][0]}: no observation rows{what}")
    src = str(path)
    if filt:
        src += " [" + ", ".join(f"{k}={v}" for k, v in filt.items()) + "]"
    return Observations(V=np.array(V), amplitude=np.array(A), stable=np.array(S, dtype=bool),
                        frequency_hz=np.array(F) if jF is not None else None, dof=dof, source=src,
                        meta={"columns": cmap, "where": filt, "path": str(path)})
