# Carving margin growing linearly with the step, fractions of the box's longest side.
schedule: linear
start_fraction: 0.0
end_fraction: 0.5
sharpness: 10.0
