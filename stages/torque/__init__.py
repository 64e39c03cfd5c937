"""The torque chain of seed 000: separate, phase-difference, track ω̃, stiffness and torque."""
