"""Data shipped with flutterlab: the Bristol flutter rig's CBC limit-cycle measurements.

The University of Bristol pitch-plunge flutter rig (NACA 0015, heave spring, pitch leaf-spring
hardening) was measured with control-based continuation (CBC): stable and CBC-stabilised unstable
LCOs at several wind speeds, for two spring configurations (thesis §4.3, Fig. 4.6; Table B.1).
The numbers come from K.H. Lee's ``Kyounghyunlee/System_ID_flutter`` (MIT licence, 2019; the
notice ships beside the file and is returned by :func:`licence`); :func:`source` gives the full
provenance and the meaning of every column.

Datasets (``flutterlab datasets`` lists them; ``--data NAME`` on the command line):

``bristol-cfg1``      configuration 1, the 8 points of the thesis (``in_8_11_subset = 1``); DoFs ``h``, ``alpha``
``bristol-cfg2``      configuration 2, the 11 points of the thesis; DoF ``h``
``bristol-cfg1-all``  configuration 1, all 9 stored points (adds the noisy unstable point at 15.8 m/s)
``bristol-cfg2-all``  configuration 2, all 12 stored rows (the 20.6 m/s unstable row is duplicated)

Columns of the file: ``config``; ``wind_speed_m_s`` (m/s); ``stability`` (``stable``/``unstable``);
``heave_amp_m`` (zero-to-peak heave amplitude, m); ``pitch_amp_rad`` (zero-to-peak pitch amplitude,
rad; cfg 1 only); ``freq_Hz`` (LCO frequency, Hz; unstable points only); ``in_8_11_subset``.
No noise levels are stored: the thesis assumes width parameters (sigma_p = 0.6 m/s for cfg 1,
0.85 m/s for cfg 2).

Example::

    from flutterlab.datasets import bristol_cbc
    obs = bristol_cbc(config=1)          # Observations: V (m/s), amplitude (m), stable, frequency_hz
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ..errors import ParameterError

__all__ = ["Dataset", "DATASETS", "list_datasets", "get_dataset", "is_dataset", "dataset_path", "load", "points",
           "bristol_cbc", "licence", "source", "columns", "file_dataset", "for_model"]

_FILE = "bristol_cbc_lco_data.csv"
_AMPLITUDE_COLUMNS = {"h": "heave_amp_m", "alpha": "pitch_amp_rad"}


@dataclass(frozen=True)
class Dataset:
    """One shipped dataset: a file, the rows that belong to it and how its columns map.

    ``columns[dof]`` maps the canonical observation columns (``V``, ``amplitude``, ``stability``,
    ``frequency_Hz``; see :mod:`flutterlab.identify.observations`) to the file's columns for the
    amplitude of ``dof``; ``where`` selects the rows.  ``model`` is the preset it was measured on,
    ``sigma`` the width parameter sigma_p (m/s) the thesis uses with it, ``units`` the unit of each
    DoF's amplitude, ``subset`` whether it holds the thesis' subset of the stored rows (else all of them).
    """

    name: str
    file: str
    description: str
    columns: dict
    where: dict
    model: str
    sigma: float
    units: dict = field(default_factory=dict)
    subset: bool = True

    @property
    def dofs(self) -> tuple:
        return tuple(self.columns)

    def column_map(self, dof: str) -> dict:
        """The canonical -> file column map for the amplitude of ``dof``."""
        if dof not in self.columns:
            raise ParameterError(f"dataset {self.name!r} has no amplitudes of DoF {dof!r}; "
                                 f"its DoFs: {', '.join(self.dofs)}")
        return dict(self.columns[dof])


def _bristol(config: int, subset: bool) -> Dataset:
    dofs = ("h", "alpha") if config == 1 else ("h",)
    cols = {d: {"V": "wind_speed_m_s", "amplitude": _AMPLITUDE_COLUMNS[d], "stability": "stability",
                "frequency_Hz": "freq_Hz"} for d in dofs}
    where = {"config": str(config)}
    if subset:
        where["in_8_11_subset"] = "1"
    n = {(1, True): 8, (1, False): 9, (2, True): 11, (2, False): 12}[(config, subset)]
    what = "the thesis' subset" if subset else "all stored rows"
    return Dataset(
        name=f"bristol-cfg{config}" + ("" if subset else "-all"), file=_FILE,
        description=f"Bristol flutter rig CBC LCOs, configuration {config}, {what} ({n} points; "
                    f"amplitudes of {', '.join(dofs)})",
        columns=cols, where=where, model=f"rig-cfg{config}", sigma=0.6 if config == 1 else 0.85,
        units={d: {"h": "m", "alpha": "rad"}[d] for d in dofs}, subset=subset)


DATASETS: dict[str, Dataset] = {d.name: d for d in (_bristol(1, True), _bristol(2, True),
                                                       _bristol(1, False), _bristol(2, False))}


def list_datasets() -> list[str]:
    """Names of the shipped datasets."""
    return list(DATASETS)


def is_dataset(name) -> bool:
    """True when ``name`` is the name of a shipped dataset."""
    return isinstance(name, str) and name.strip().lower() in DATASETS


def get_dataset(name: str) -> Dataset:
    """The :class:`Dataset` called ``name`` (case-insensitive)."""
    key = str(name).strip().lower()
    if key not in DATASETS:
        raise ParameterError(f"unknown dataset {name!r}; shipped datasets: {', '.join(DATASETS)}")
    return DATASETS[key]


def columns(dof: str, name: str = "bristol-cfg1") -> dict:
    """``{"V": ..., "amplitude": ...}``: the columns of dataset ``name``'s file that hold the speed and
    the amplitude of ``dof`` (the Bristol file: ``wind_speed_m_s``; ``heave_amp_m`` for ``h``,
    ``pitch_amp_rad`` for ``alpha``, in every configuration's rows).  The stability and frequency
    columns keep their canonical names' defaults.  An unknown ``dof`` raises ParameterError."""
    ds = get_dataset(name)
    if dof not in _AMPLITUDE_COLUMNS:
        raise ParameterError(f"the file of dataset {ds.name!r} holds amplitudes of {', '.join(_AMPLITUDE_COLUMNS)}, "
                             f"not of {dof!r}")
    return {"V": next(iter(ds.columns.values()))["V"], "amplitude": _AMPLITUDE_COLUMNS[dof]}


def file_dataset(header) -> str | None:
    """The name of the shipped dataset whose file has the columns of ``header`` (a CSV header line or
    a list of column names), None for a file of another layout (e.g. the documented observation format)."""
    for ds in DATASETS.values():
        speed = next(iter(ds.columns.values()))["V"]
        if (speed in header) if isinstance(header, str) else (speed in [str(c).strip() for c in header]):
            return ds.name
    return None


def for_model(model: str, subset: bool | None = None) -> list[str]:
    """Names of the shipped datasets measured on ``model`` (a preset whose name starts with the
    dataset's ``model``, e.g. ``rig-cfg1-lee-2dof`` for ``bristol-cfg1``); ``subset`` True / False
    keeps the thesis' subsets / the all-rows datasets only.  Empty for a model without measurements."""
    return [d.name for d in DATASETS.values() if str(model).startswith(d.model) and (subset is None or d.subset == subset)]


def _data_file(filename: str) -> Path:
    p = resources.files(__name__).joinpath("data", filename)
    path = Path(str(p))
    if not path.is_file():  # pragma: no cover - an installation without its package data
        raise FileNotFoundError(f"flutterlab's package data file {filename} is missing from {path.parent}")
    return path


def dataset_path(name: str = "bristol-cfg1") -> Path:
    """Path of the (read-only) file that holds dataset ``name``, inside the installed package."""
    return _data_file(get_dataset(name).file)


def points(name: str, dof: str = "h") -> dict | None:
    """``{"V", "amplitude", "stable"}`` lists of dataset ``name`` for ``dof`` (rows without that amplitude
    left out), read with the csv module only: light enough for figures and overlays.  None when the
    dataset has no amplitudes of ``dof``.  :func:`load` is the checked reader for identification."""
    import csv

    ds = get_dataset(name)
    if dof not in ds.columns:
        return None
    cmap = ds.columns[dof]
    V, A, S = [], [], []
    with dataset_path(ds.name).open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            if any((row.get(k) or "").strip() != v for k, v in ds.where.items()):
                continue
            a = (row.get(cmap["amplitude"]) or "").strip()
            if not a:
                continue
            V.append(float(row[cmap["V"]]))
            A.append(float(a))
            S.append(row[cmap["stability"]].strip().lower() == "stable")
    return {"V": V, "amplitude": A, "stable": S}


def load(name: str, dof: str = "h", columns=None, where=None):
    """Observations of dataset ``name`` for the amplitude of ``dof``.

    ``columns`` (dict or ``["NAME=COL", ...]``) overrides entries of the dataset's column map,
    ``where`` adds row filters to the dataset's own (see :func:`flutterlab.identify.read_observations`).
    Returns :class:`flutterlab.identify.Observations` with V in m/s and the amplitude in the DoF's
    SI unit; ``source`` names the dataset and ``meta["dataset"]`` holds its name.
    """
    from ..identify.observations import read_observations
    from ..namevalue import parse_pairs

    ds = get_dataset(name)
    cmap = ds.column_map(dof)
    cmap.update(parse_pairs(columns, "--columns"))
    filt = dict(ds.where)
    filt.update(parse_pairs(where, "--where"))
    obs = read_observations(dataset_path(ds.name), dof=dof, columns=cmap, where=filt)
    extra = {k: v for k, v in filt.items() if ds.where.get(k) != v}
    obs.source = f"dataset {ds.name}" + (" [" + ", ".join(f"{k}={v}" for k, v in extra.items()) + "]" if extra else "")
    obs.meta["dataset"] = ds.name
    return obs


def bristol_cbc(config: int = 1, dof: str = "h", subset: bool = True):
    """The Bristol rig's CBC LCO observations of ``config`` (1 or 2) for the amplitude of ``dof``.

    ``dof="h"`` (heave, m) for both configurations, ``"alpha"`` (pitch, rad) for configuration 1
    only.  ``subset=True`` keeps the thesis' 8 (cfg 1) / 11 (cfg 2) points, ``False`` every stored row.
    Frequencies (Hz) are there for the unstable points, NaN for the stable ones.
    """
    if config not in (1, 2) or isinstance(config, bool):
        raise ParameterError(f"config must be 1 or 2, got {config!r}")
    return load(f"bristol-cfg{config}" + ("" if subset else "-all"), dof=dof)


def licence(name: str = "bristol-cfg1") -> str:
    """The licence notice of dataset ``name`` (MIT, K.H. Lee 2019 for the Bristol data)."""
    ds = get_dataset(name)
    return _data_file(Path(ds.file).stem + ".LICENSE.txt").read_text(encoding="utf-8")


def source(name: str = "bristol-cfg1") -> str:
    """Where dataset ``name`` comes from and what its columns mean (the shipped SOURCE note)."""
    ds = get_dataset(name)
    return _data_file(Path(ds.file).stem + ".SOURCE.md").read_text(encoding="utf-8")
