"""Writers of the plant's file formats, the exact inverses of the readers' contract.

One module per format (``docs/formats.md``): :mod:`.dfq` (Q-DAS ASCII),
:mod:`.calypso` (ZEISS CALYPSO table files), :mod:`.bench_tdms` (NI TDMS),
:mod:`.bench_csv` (bench CSV) and :mod:`.product` (product design TOML).
Each takes values in canonical units and writes them the way the plant's
software does, byte conventions included.
"""

from rackqc.sample_data.writers._cmm import Characteristic, RackMeasurement
from rackqc.sample_data.writers.bench_csv import write_bench_csv
from rackqc.sample_data.writers.bench_tdms import write_bench_tdms
from rackqc.sample_data.writers.calypso import write_calypso
from rackqc.sample_data.writers.dfq import write_dfq
from rackqc.sample_data.writers.product import product_toml, write_product

__all__ = ["Characteristic", "RackMeasurement", "write_bench_csv", "write_bench_tdms",
           "write_calypso", "write_dfq", "product_toml", "write_product"]
