"""Tolerance design (seed §8): which rack accuracy the customer's functional limits need.

A Monte Carlo over racks of a product: racks drawn from the plant's own fitted
scatter (:mod:`rackqc.design.scatter`) or from that scatter rescaled to an
ISO 1328-1 flank tolerance class, predicted with the analytical model on the
product's nominal bench cycle and judged with the quality stage's checks
(:mod:`rackqc.design.judge`); yields with their Monte Carlo interval, the
share of the failures each characteristic drives, and the what-if of one
characteristic at a class (:mod:`rackqc.design.montecarlo`). What the store
says about the plant (:mod:`rackqc.design.plant`) and the report the command
and the page show (:mod:`rackqc.design.tolerance`). docs/tolerance.md.

Floor: between the read side (which it reads the plant's scatter through) and the CLI.
"""
