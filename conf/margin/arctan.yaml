# Carving margin (workers.margins): supervision only for proxies within this distance of new
# surface, as a fraction of the box's longest side. The paper's arctan growth, ~0 -> ~half the box.
schedule: arctan
start_fraction: 0.0
end_fraction: 0.5
sharpness: 10.0
