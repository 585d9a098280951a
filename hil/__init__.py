"""hil: a networked hardware-in-the-loop emulator for passivity-based attack detection.

Implements Purohit and Jain, "Passivity-based Attack Identification and Mitigation with
Event-triggered Observer Feedback and Switching Controller". See README.md and docs/design.md.
"""

__version__ = "0.1.0"
