"""Agents: everything a robot decides, from its inbox only.

Pure modules (`geometry`, `pid`, `bso`, `tuner`, `formation`, `avoidance`, `route`, `robot`)
import numpy and the standard library only; `node` wraps a `Robot` in a Zenoh process.
"""
