"""The PLC-side controller, emulated: scan cycle, axes, jaw, sequencer, alarms, bus servers."""
