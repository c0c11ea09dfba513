"""A synthetic steering-gear plant for demos and tests: ``rackqc.sample_data.plant.generate_plant``.

:mod:`rackqc.sample_data.writers` writes every file format of the data contract;
:mod:`rackqc.sample_data.plant` uses them to fill an inbox with the files of a whole
plant, and writes the truth behind them beside it.
"""

from pathlib import Path

#: The small plant committed for ``rackqc demo``; regenerate it with
#: ``rackqc sample-data rackqc/sample_data/demo_plant --sets 30 --seed 2026 --hidden pinion_runout``.
DEMO_PLANT = Path(__file__).resolve().parent / "demo_plant"
