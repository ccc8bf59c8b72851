"""Structured fuzzer of the recording readers (see ``readers.READERS``, ``runner.run``).

``python -m tests.fuzz --cases N`` runs N cases; the test suite runs a bounded sample.
"""
