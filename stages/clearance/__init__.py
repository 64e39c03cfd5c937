"""The blade tip clearance chain (seed 001): passage detection, numbering, clearance."""
