# Rubric for Assignment 1: Semantic Landmark Extraction and Classification.
# Points come from the assignment's own table (section 6.1) and deductions (6.2). Every
# threshold a check uses is a value here, so a TA can change it without touching code.
id: assignment1
title: "Assignment 1: Semantic Landmark Extraction and Classification"
version: 1

# Recordings graded by default: bundled, each NAME/ with NAME.truth.json beside it.
recordings: [rgbd_bag_0, rgbd_bag_1, rgbd_bag_2, stress_wall, stress_table, stress_close_pair,
             stress_half_view, stress_far]
# Graded but never shipped to students (grader build student) nor run by grader check.
hidden_recordings: [stress_wall, stress_table, stress_close_pair, stress_half_view, stress_far]
topic: /oakd/points
scan_rules: assignment1/scan.yaml
questions: assignment1/questions.yaml

limits:
  submission_seconds: 600     # wall time for the whole submission
  # A hang detector, not a speed limit (the lag check charges slowness, once): one callback
  # or method probe is killed after this long. 120 s is 12x a slow-but-correct node's 10 s on
  # a 1280x720 frame (normals in a Python loop), and short enough that a node that hangs on
  # every frame still has its restarts and its methods' probes inside submission_seconds.
  callback_seconds: 120
  memory_mb: 3072             # address space of the worker
  open_files: 256
  max_restarts: 3             # worker restarts after a hang or crash before the rest is skipped
  output_mb: 256              # published data kept per frame

seed: 20261212
# The ROS 2 distro the worker's stand-in models: humble (the course's) or jazzy. Humble's
# generated setters check every byte of a `bytes` value assigned to an array field (seconds for
# a full-size cloud); Jazzy's skip every field check unless ROS_PYTHON_CHECK_FIELDS=1.
ros: humble

timing:
  recording: rgbd_bag_1       # full-resolution copy, generated deterministically into the cache
  frames: 8                   # frames of it replayed for timing
  rate: 0.5                   # ros2 bag play --rate
  queue_depth: 10             # default when the subscription's depth cannot be read
  reference_nominal_seconds: 0.15  # the reference's budgeted median; a slower machine stretches the period
  # Humble's sequence setters check a bytes value one element at a time in Python; the stand-in
  # counts those elements and charges them at this rate on the nominal machine (the one on which
  # the reference takes reference_nominal_seconds), the course's stated assumption, like the
  # reference's 150 ms. Measured by bench/setter_rate.py (the setter's loop as the stand-in ran
  # it, over the reference's CPU time a 1280x720 timing frame, one BLAS thread as in the
  # sandbox; 2 shared vCPUs, load 1.1-1.4): median 180.4 ns of 27 rounds (idle 200.8, two busy
  # processes beside 179.7, 0.5-vCPU quota 175.6; all 165.4-210.0). A grade of the old code
  # agrees: 913 ms scaled for 5.37 M elements a frame, 170 ns.
  humble_check_ns_per_element: 180
  simulate_seconds: 60        # length of the simulated looped playback

categories:
  preprocessing:
    title: Data Preprocessing
    max_score: 3
    checks:
      - id: box_filter
        name: Box filter
        points: 1
        public: true
      - id: voxel_grid
        name: Voxel downsampling
        points: 1
        public: true
        params: {count_tolerance: 0.02}
      - id: lag
        name: No significant lag at 0.5x playback
        points: 1
        public: true
        params: {full_fraction: 0.90, half_fraction: 0.50}

  plane_segmentation:
    title: Plane Segmentation
    max_score: 3
    checks:
      - id: plane_removal
        name: Floor, ceiling and table removed; cylinders kept; walls not taken for the floor
        points: 3
        public: true
        params:
          removed_fraction: 0.90     # of the floor/ceiling/table cells, share left empty
          kept_fraction: 0.90        # of the cylinder cells, share still holding points
          wall_kept_fraction: 0.50   # of a wall's cells (a wall must not be taken for the floor)
          grid: 0.04                 # comparison cell size, metres
          box_min: [-1.0, -0.6, 0.2] # the skeleton's box: truth points are judged inside it
          box_max: [1.0, 0.6, 2.0]
          plane_margin: 0.03         # cylinder points this close to a floor may go with it
          min_cells: 5               # a surface with fewer cells in view is not judged

  cylinder_detection:
    title: Cylinder Detection
    max_score: 5
    checks:
      - id: cylinder_f1
        name: Cylinders found where they are, with the right radius
        points: 5
        public: true
        params:
          min_visible_points: 200
          match_distance: 0.10
          full_center: 0.03
          full_radius: 0.01
          half_center: 0.06
          half_radius: 0.02
          f1_for_full: 0.9
          box_min: [-1.0, -0.6, 0.2]
          box_max: [1.0, 0.6, 2.0]
          bias_offset: 0.015         # centres this far toward the camera count as biased ...
          bias_fraction: 0.70        # ... when this share of the matches are

  semantic_labeling:
    title: Semantic Labeling
    max_score: 3
    checks:
      - id: rgb_to_hsv
        name: rgb_to_hsv agrees with colorsys
        points: 1
        public: true
        params: {samples: 1000, hue_tolerance_deg: 0.5, sv_tolerance: 0.005, agree_fraction: 0.99}
      - id: color_labels
        name: Red, green and blue cylinders labelled correctly
        points: 2
        public: true
        params: {match_distance: 0.10, accuracy_for_full: 0.9, min_visible_points: 200}

  ros_integration:
    title: ROS Integration
    max_score: 1
    checks:
      - id: stage_clouds
        name: Pipeline stages published as well-formed PointCloud2
        points: 0.5
        public: true
      - id: markers
        name: Upright CYLINDER markers in the input frame
        points: 0.5
        public: true
        params: {upright_tolerance_deg: 10}

  pink_bonus:
    title: Pink cylinder (bonus)
    max_score: 1
    bonus: true
    checks:
      - id: pink
        name: Pink cylinder labelled pink
        points: 1
        public: false      # hidden in the graded results until published ...
        self_check: true   # ... but `grader check` runs it on the public rgbd_bag_2
        params: {fraction: 0.70, match_distance: 0.10, min_visible_points: 200}

deductions:
  - id: banned_libraries
    name: Use of banned libraries
    points: -5
    once: true
  - id: oral_checkoff
    name: Oral checkoff
    points: null          # entered by the TA (grader checkoff record)
