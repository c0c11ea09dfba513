"""Lightweight quasi-static multibody model of the rack-and-pinion mesh (seed §4, docs/physics.md)."""

from rackqc.physics.multibody.model import MultibodyModel, MultibodyResult

__all__ = ["MultibodyModel", "MultibodyResult"]
