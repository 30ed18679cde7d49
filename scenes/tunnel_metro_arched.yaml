# A single-track metro tunnel: an arch of radius 2.75 m over a flat track bed 1.0 m
# above the lowest point of the circle (4.5 m high, 5.2 m wide at the floor), 500 m
# straight, a 40-degree right bend of 400 m radius (the arch is a torus), 700 m
# straight; concrete lining, a rock-like track bed (eps_r 5, 0.01 S/m). The access
# point sits on the wall at 3.5 m. `objects:` is a 32-facet mesh of the same tunnel
# (scenes/meshes/tunnel_metro_arched.ply) for the mesh-based solvers.
name: tunnel_metro_arched
description: Arched metro tunnel (circle with a flat floor), 1.48 km with a 400 m bend
tunnel:
  profile: {shape: circular, radius: 2.75, floor_height: 1.0}
  sections:
    - {kind: straight, length: 500}
    - {kind: curved, radius: 400, angle_deg: 40, turn: right}
    - {kind: straight, length: 700}
  materials: {walls: itu_concrete, floor: {eps_r: 5.0, sigma: 0.01}}
objects:
  - {name: tunnel, mesh: meshes/tunnel_metro_arched.ply, material: itu_concrete}
transmitters:
  - {name: ap, position: [10.0, 1.8, 3.5]}
