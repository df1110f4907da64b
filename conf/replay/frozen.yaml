# No learning: weights stay as initialised (or as loaded); explorers never wait.
depth: 0
occupancy: 0
coverage: 0
