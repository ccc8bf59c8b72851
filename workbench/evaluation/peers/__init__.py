"""Peer libraries run on a recording: attitude filters and python-ins."""
