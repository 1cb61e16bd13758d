"""Launcher: the `launcher` command (simulate, spawn, ...), run logs and summaries."""
