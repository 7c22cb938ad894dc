"""The sensor-triggered tray conveyor and the bench world it carries."""
