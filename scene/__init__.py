"""Bench scene renderer: seeded, realistic top-view photographs of plug trays with per-cell truth.

Used to train and test the classifier and as the emulator's bench camera; imports only core.
"""
