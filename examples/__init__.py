"""Example controllers for the controller API (agents/api.py, docs/controllers.md):
`examples.flocking:Reynolds` and `examples.consensus:HeadingConsensus`."""
