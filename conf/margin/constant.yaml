# Constant carving margin (end_fraction of the box's longest side at every step).
schedule: constant
start_fraction: 0.0
end_fraction: 0.25
sharpness: 10.0
