# Memory-replay updates per NBV step inserted by any explorer (paper: 5 depth, 1 occupancy, 1 coverage).
depth: 5
occupancy: 1
coverage: 1
