"""Identification viewers: set up and run SDB / IDB / PIDB, step through its iterations, rank models.

* :class:`IterationViewer` shows a list of :class:`flutterlab.identify.IterationRecord` one
  iteration at a time (``index``; previous / next / slider / play): the prior box with the
  training runs (new and held), the posterior scatter with marginal histograms, surrogate
  accuracy and std against sigma_p^n over the iterations, the probabilistic bifurcation diagram
  (mean, aleatory and polymorphic 95 % bands) with the observations, the stability likelihood,
  and a table of all iterations (the columns of thesis Table 5.2).  It never recomputes: every
  plot is drawn from the records.  Records of an arclength identification (bands along the
  normalised arclength ``s``, issue #5) are drawn as V-amplitude curves: the mean curve (solid
  where P(stable) >= 0.5, dashed elsewhere, never joined across a gap), the polymorphic envelope
  ellipses of the predicted points (:class:`flutterlab.surrogate.Ellipse`) filled by P(stable),
  the aleatory ellipses, and P(stable) against ``s``.
* :class:`IdentifyViewer` loads observations (the Bristol rig file as it is when present, or an
  uploaded CSV in the documented format or with a column mapping), takes the model, DoF,
  parameters, prior box, sigma_p, scheme and sampler, runs the identification in the session's
  worker thread with progress and Stop, and feeds its records to an :class:`IterationViewer` as
  they arrive.  With the ``tr9`` model it offers the thesis' TR9 pseudo data (§6.5, dataset 1 on
  the beta_1C amplitude, dataset 2 on the wing-tip deflection; generated in the worker thread by
  :func:`flutterlab.identify.pseudo.tr9_pseudo_data` and kept per (dataset, seed) for the server's
  sessions) and identifies Kb2, Kb3 on the whirl branch from the second flutter onset with
  arclength surrogates.  Saved records (``records.json``) can be downloaded and opened again.
* :class:`SelectionViewer` ranks candidate nonlinearities by evidence and quality.

Modules: ``iterations`` (:class:`IterationViewer`), ``setup`` (:class:`IdentifyViewer`, the run
budgets and upload limits), ``selection`` (:class:`SelectionViewer`), ``records`` (plot columns,
tables, ``records.json`` and findings of records: no widgets), ``tr9data`` (the pseudo data shared
by the sessions).  What a model needs (sigma_p, H, onset and speed range, data sources, prior box)
comes from the engine, :func:`flutterlab.identify.presets.identification_defaults`; the shipped
files' columns from :mod:`flutterlab.datasets`.
"""

from .iterations import IterationViewer
from .records import arclength_columns, findings_markdown, iteration_columns, records_json, records_table
from .selection import SelectionViewer
from .setup import (ARCLENGTH_BUDGETS, BUDGETS, MAX_DATA_BYTES, MAX_RECORDS_BYTES, MODEL_SETTINGS, TR9_SOURCES,
                    IdentifyViewer)
from .tr9data import tr9_observations

__all__ = ["IterationViewer", "IdentifyViewer", "SelectionViewer", "MAX_DATA_BYTES", "MAX_RECORDS_BYTES",
           "records_table", "BUDGETS", "ARCLENGTH_BUDGETS", "MODEL_SETTINGS", "TR9_SOURCES", "iteration_columns",
           "arclength_columns", "tr9_observations", "records_json", "findings_markdown"]
