"""The outer shell: command-line interface and report. Calls the library; never imported by it."""
