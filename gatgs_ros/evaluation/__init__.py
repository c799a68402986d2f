"""Evaluation of section 5: ``gatgs bench`` (run, aggregate, report, figures) and ``render``."""
