"""The study (``cpt study``): a plan of named parts, each a campaign or a sweep, and the tables of
docs/results.md rendered from their summary files.

- ``parts``: ``Part``, ``PLAN``, ``select``, and what the study adds per part (study.json);
- ``run``: ``run_study(out, parts, runs=..., ...)`` and ``run_part``, the library entry points;
- ``figures``: the study's figures; ``tables``: tables.md and the report's generated blocks;
- ``quotes``: the numbers the report's prose quotes (inline blocks); ``arithmetic``: section 5.1.
"""

from services.experiments.study.parts import PLAN, Part, StudyError, select
from services.experiments.study.run import run_part, run_study

__all__ = ["PLAN", "Part", "StudyError", "run_part", "run_study", "select"]
