"""Shared foundation: tray geometry, teach-in, typed configuration, the bus contract.

Everything else imports from here; this package imports nothing of the suite's.
"""
