# raypath batch examples/batch_example.yaml --out batch-out    (about 10 s on two cores)
#
# Every job runs the CLI command of its kind with these parameters as its options
# (README, "Batch jobs"); lists under sweep.params are expanded into one job each.
jobs:
  # an optical-wireless designer sweeps a photodiode over Barry's room A (3 x 3 points)
  - name: room-a-sweep
    kind: optical-ir
    scene: barry1993_a
    params: {paths: 20000, seed: 1}
    sweep:
      mode: product
      params:
        receiver:
          - "{position: [1.0, 1.0, 0.0], normal: [0, 0, 1], area_m2: 1e-4, fov_deg: 85}"
          - "{position: [2.5, 1.0, 0.0], normal: [0, 0, 1], area_m2: 1e-4, fov_deg: 85}"
          - "{position: [4.0, 1.0, 0.0], normal: [0, 0, 1], area_m2: 1e-4, fov_deg: 85}"
        bounces: [1, 3]
  # and two LED layouts, each with its own Lambertian order (zip: one job per pair)
  - name: room-b-layouts
    kind: optical-ir
    scene: barry1993_b
    params: {paths: 20000, bounces: 3, seed: 2}
    sweep:
      mode: zip
      params:
        source:
          - "{position: [2.5, 2.5, 3.0], direction: [0, 0, -1], lambertian_order: 1}"
          - "{position: [1.0, 1.0, 3.0], direction: [0, 0, -1], lambertian_order: 3}"
        receiver:
          - "{position: [2.5, 2.5, 0.0], normal: [0, 0, 1]}"
          - "{position: [1.0, 1.0, 0.0], normal: [0, 0, 1]}"
  # a radio engineer's receiver track down the street canyon: one CIR per point
  - name: canyon-track
    kind: cir
    scene: street_canyon
    params: {tx: [-60, 0, 8], rx-line: "-40,2,1.5:40,2,1.5:9", max-reflections: 2,
             band: "3.3e9:3.7e9", points: 512}
  # a small coverage map at two frequencies
  - name: canyon-map
    kind: coverage
    scene: street_canyon
    params: {tx: [-60, 0, 8], height: 1.5, cell: 4, max-reflections: 2}
    sweep: {params: {frequency: [2.4e9, 3.5e9]}}
  # the received power along a straight rectangular tunnel
  - name: tunnel
    kind: tunnel
    scene: tunnel_straight_rect
    params: {rx-axis: "20:300:15", rays: 20000, max-reflections: 12}
