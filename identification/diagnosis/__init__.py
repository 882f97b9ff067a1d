"""Diagnosis: where the model misses the plant, which unmodelled effect causes it, and how
far the gap shrinks once that effect is added.

``report = diagnose(model, experiments, DiagnosisSettings(...))`` (:mod:`._diagnose`);
the pieces: :mod:`.cases` (training / held-out data), :mod:`.localize` (where),
:mod:`.rank` and :mod:`.candidates` (which), :mod:`.sindy` (sparse regression),
:mod:`.report` (Markdown and plots).
"""
from ._diagnose import DiagnosisReport, DiagnosisSettings, diagnose

__all__ = ["diagnose", "DiagnosisReport", "DiagnosisSettings"]
