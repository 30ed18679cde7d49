# Through-wall radar: a room behind a 20 cm concrete wall with plaster on both sides
# (one face at y = 0 carrying the layer stack), a metal cabinet and a person
# (a lossy dielectric cylinder) in the room, the radar on a track 15 cm in front of
# the wall (y = -0.15 m) at 1 m height. See `raypath radar` and simulator/radar.py.
name: radar_wall
description: Through-wall UWB radar (multilayer wall, metal cabinet, person)
materials:
  wall: {layers: [[itu_plasterboard, 0.01], [itu_concrete, 0.2], [itu_plasterboard, 0.01]]}
  # Human body at 1-4 GHz, roughly skin/muscle averaged (eps_r, sigma [S/m]); a thick
  # slab, so that it acts as a lossy half-space.
  body: {eps_r: 40.0, sigma: 1.2, thickness: 0.34}
objects:
  - name: front_wall
    quad: [[-2.5, 0, 0], [2.5, 0, 0], [2.5, 0, 2.6], [-2.5, 0, 2.6]]
    material: wall
  - name: back_wall
    quad: [[-2.5, 4, 0], [2.5, 4, 0], [2.5, 4, 2.6], [-2.5, 4, 2.6]]
    material: itu_concrete
    thickness: 0.2
  - name: floor
    quad: [[-2.5, -1, 0], [2.5, -1, 0], [2.5, 4, 0], [-2.5, 4, 0]]
    material: itu_concrete
    thickness: 0.2
  - name: cabinet
    box: {min: [-0.8, 1.2, 0.0], max: [-0.3, 1.6, 1.6]}
    material: itu_metal
  - name: person
    cylinder: {centre: [0.55, 2.2], radius: 0.17, z: [0.0, 1.75], segments: 18}
    material: body
radar:
  track: [[-1.2, -0.15, 1.0], [1.2, -0.15, 1.0]]
  step_m: 0.05
  band_hz: [1.0e9, 4.0e9]
  points: 1024
  baseline_m: 0.0
  antenna: radar_horn_pattern.csv
  boresight: [0, 1, 0]
  # through the wall and back, and the first target-wall multiple (T R R R T)
  max_reflections: 3
  max_transmissions: 2
  max_depth: 5
  surface_model: multilayer
  pruning: graph
