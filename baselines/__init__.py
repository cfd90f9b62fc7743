"""Baseline scripts (thin wrappers around :mod:`splitflyer_env`)."""
