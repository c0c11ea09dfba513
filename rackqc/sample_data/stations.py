"""The plant's measuring rooms and test benches, and how each one writes its files.

Each CMM and each bench writes its files its own way (the software and its
settings differ), so together they use every variant of ``docs/formats.md``:

======  ========  ===========================================================
CMM1    DFQ       compact value lines, all 10 fields, cp1252, CRLF, ``.``, µm/deg
CMM2    DFQ       K-field form, UTF-8 with BOM, LF, ``,``, µm/deg
CMM3    DFQ       compact, 3 fields + K0006/K0008 lines, UTF-8, LF, ``,``, um/deg, flank form
CMM4    DFQ       compact and K-field mixed in one file, UTF-8 BOM, CRLF, ``.``, µm/°
CMM5    CALYPSO   with ``unit`` column and ``_hdr.txt``
CMM6    CALYPSO   no ``unit`` column, ``_hdr.txt`` for two files in three
EOL-1   rack TDMS; pinion CSV (N*m); pinion encoder zeroed at start
EOL-2   rack CSV deg/um/N; pinion CSV (Nm); zeroed at start
EOL-3   rack CSV arcmin/mm/kN; pinion TDMS; free multi-turn count
EOL-4   rack CSV mrad/µm/N; pinion CSV (N*m); free multi-turn count
======  ========  ===========================================================

Rack-drive runs use the bench's single-turn encoder (angle wraps at 360°),
pinion-drive runs the multi-turn one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class CmmMachine:
    """A CMM and the report files its software writes."""

    name: str
    software: str                        # "dfq" or "calypso"
    share: float                         # share of the racks it measures
    operators: tuple[str, ...]
    # DFQ settings
    form: str = "compact"                # "compact", "kfield" or "mixed"
    encoding: str = "cp1252"
    newline: str = "\r\n"
    decimal: str = "."
    n_fields: int = 10
    batch_operator_lines: bool = False
    pitch_unit: str = "µm"
    angle_unit: str = "deg"
    gage: str = "CONTURA"
    measures_form: bool = False
    racks_per_file: tuple[int, int] = (1, 8)
    # CALYPSO settings
    unit_column: bool = True
    hdr_share: float = 1.0
    serial: str = ""

    def describe(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k not in ("share", "operators")}


@dataclass(frozen=True)
class BenchFile:
    """How a bench writes one test: the format and the units of its channels."""

    format: str                          # "tdms" or "csv"
    units: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class BenchStation:
    """An end-of-line test bench: its files, its sensors' noise (1 σ, canonical units)."""

    name: str
    share: float
    operators: tuple[str, ...]
    rack_drive: BenchFile
    pinion_drive: BenchFile
    pinion_zero_at_start: bool           # multi-turn encoder zeroed when the pinion drive starts
    noise: dict[str, float]

    def file_for(self, test: str) -> BenchFile:
        return self.rack_drive if test == "rack_drive" else self.pinion_drive

    def describe(self) -> dict:
        return {"rack_drive": asdict(self.rack_drive), "pinion_drive": asdict(self.pinion_drive),
                "pinion_zero_at_start": self.pinion_zero_at_start, "noise": dict(self.noise)}


CMM_MACHINES: tuple[CmmMachine, ...] = (
    CmmMachine("CMM1", "dfq", 0.25, ("7", "12"), form="compact", encoding="cp1252", newline="\r\n",
               decimal="."),
    CmmMachine("CMM2", "dfq", 0.20, ("3", "9"), form="kfield", encoding="utf-8-sig", newline="\n",
               decimal=",", racks_per_file=(1, 4)),
    CmmMachine("CMM3", "dfq", 0.15, ("21",), form="compact", encoding="utf-8", newline="\n", decimal=",",
               n_fields=3, batch_operator_lines=True, pitch_unit="um", measures_form=True, gage="PRISMO"),
    CmmMachine("CMM4", "dfq", 0.15, ("5", "14"), form="mixed", encoding="utf-8-sig", newline="\r\n",
               decimal=".", batch_operator_lines=True, angle_unit="°", gage="ACCURA"),
    CmmMachine("CMM5", "calypso", 0.15, ("QS-07", "QS-11"), serial="610032"),
    CmmMachine("CMM6", "calypso", 0.10, ("QS-02",), unit_column=False, hdr_share=2 / 3, serial="610045"),
)

BENCH_STATIONS: tuple[BenchStation, ...] = (
    BenchStation("EOL-1", 0.30, ("4711", "4712"), BenchFile("tdms"), BenchFile("csv", {"pinion_torque": "N*m"}),
                 True, {"rack_roll": 0.0006, "yoke_position": 0.35, "rack_force": 1.5, "pinion_torque": 0.005}),
    BenchStation("EOL-2", 0.25, ("0815", "2207"),
                 BenchFile("csv", {"rack_roll": "deg", "yoke_position": "um", "rack_force": "N"}),
                 BenchFile("csv", {"pinion_torque": "Nm"}),
                 True, {"rack_roll": 0.0008, "yoke_position": 0.40, "rack_force": 2.0, "pinion_torque": 0.008}),
    BenchStation("EOL-3", 0.25, ("4711", "3141"),
                 BenchFile("csv", {"rack_roll": "arcmin", "yoke_position": "mm", "rack_force": "kN"}),
                 BenchFile("tdms"),
                 False, {"rack_roll": 0.0008, "yoke_position": 0.45, "rack_force": 2.0, "pinion_torque": 0.010}),
    BenchStation("EOL-4", 0.20, ("1618",),
                 BenchFile("csv", {"rack_roll": "mrad", "yoke_position": "µm", "rack_force": "N"}),
                 BenchFile("csv", {"pinion_torque": "N*m"}),
                 False, {"rack_roll": 0.0005, "yoke_position": 0.30, "rack_force": 1.5, "pinion_torque": 0.006}),
)
