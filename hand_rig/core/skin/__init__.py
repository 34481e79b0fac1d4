"""Skin from two range scans (paper §4): generator, IO, registration, sectioning, quality."""
