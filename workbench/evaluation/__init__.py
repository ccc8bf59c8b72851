"""Evaluation on recordings: replay, peer libraries, metrics, noise identification, spectra
and design cards."""
