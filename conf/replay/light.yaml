# One update of each network per inserted step (faster learner on small machines).
depth: 1
occupancy: 1
coverage: 1
