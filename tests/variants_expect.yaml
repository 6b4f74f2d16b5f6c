# Expected grades of the example submissions built by fixtures/submissions/variants/make_variants.py.
#
# Each variant is graded by the real `grader run` on tests/graderun.py's small rubric (2 timing
# frames) and on the recordings in `bags` (default below). Per variant:
#   why           what it is and why it should score what it does
#   slow          false: in the default suite (keep it to a few); true (default): @pytest.mark.slow
#   scores        check id -> expected score, overriding the defaults (full marks);
#                 a number must match, a list [lo, hi] is an inclusive range (used only where the
#                 score depends on measured time or on per-frame geometry, with why)
#   deduction     the total of extra_data.deductions (default 0)
#   evidence      deduction evidence entries that must exist (each key's value a substring)
#   output        check id (or "run" for the top-level output) -> phrases that must appear
#   not_output    ... phrases that must not appear
#   interpretations  check id -> phrases in that test's extra_data.interpretations
#   review / not_review  phrases in / not in extra_data.review
#   graded_file   extra_data.graded_file
#   frames_ok     "N of M": the run output says the node processed N of M frames without error
# The frame counts include the 2 full-resolution timing frames.

defaults:
  bags: [rgbd_bag_2]   # 4 frames: red, pink and blue cylinders
  scores: {box_filter: 1, voxel_grid: 1, lag: 1, plane_removal: 3, cylinder_f1: 5, rgb_to_hsv: 1,
           color_labels: 2, stage_clouds: 0.5, markers: 0.5, pink: 1}

variants:
  # ------------------------------------------------------------------ common bugs (FACTS.md)
  bug_surface_axis:
    why: >
      Every centre one radius (5.5 cm) toward the camera: each match is a half match (3-6 cm), so
      the weighted F1 is 0.5 and the score 5 x 0.5 / 0.9 = 2.78; the labels are read within 10 cm
      and cost nothing twice. A centre error is allowed to push an odd match past 6 cm: [2.2, 2.8].
    scores: {cylinder_f1: [2.2, 2.8]}
    output: {cylinder_f1: [toward the camera]}
  bug_mean_center:
    why: >
      The mean of the visible inliers sits about 2r/pi = 3.5 cm toward the camera: half matches,
      as bug_surface_axis, and the same bias message.
    scores: {cylinder_f1: [2.2, 2.8]}
    output: {cylinder_f1: [toward the camera]}
  bug_identity_orientation:
    slow: false
    why: >
      Identity orientation lays the markers along z: the markers check fails with the hint about
      the skeleton's quaternion; detection reads the marker position and scores in full. No
      pink cylinder in rgbd_bag_0.
    bags: [rgbd_bag_0]
    scores: {markers: 0, pink: 0}
    output: {markers: ["0.7071"]}
  bug_struct_decode:
    why: >
      struct.unpack per point and field: about 2 to 3.6 s of CPU per full-resolution frame on
      a shared 2-vCPU machine, 13 to 17 times the reference's (the median of each's timing
      runs; bench/timing_stability.py in two stops, idle, busy, quota and batch;
      test_variant_slow): 1.95 to 2.55 s at the reference's budgeted 150 ms. Playback at one
      cloud a second answers half of them up to 2.05 s, and the higher verdict is given up to
      a cost 20% lower (the measurement's spread between grades), about 2.5 s: in this stop's
      20 bench grades half 19 times, zero once (2.55 s, in a batch). A pure-Python decoder's
      CPU time over the NumPy reference's moves that much with the machine, so this node falls
      either side of the band's end: half or zero. Everything else is full.
    scores: {lag: [0, 0.5]}
    output: {lag: [backlog grows, "times the reference's"]}
  bug_read_points_lists:
    why: >
      As bug_struct_decode, decoding through read_points into a list of lists: about 20 times
      the reference's CPU time, 3 s at its budget, a third of the clouds answered: no lag point
      on any machine.
    scores: {lag: 0}
    output: {lag: [backlog grows]}
  slow_bytes_setter:
    why: >
      The reference with its stage clouds' data assigned as bytes: Humble's setter checks each
      byte in Python, about 5.4 MB a 1280x720 timing frame. The stand-in counts them and the lag
      check charges them at the rubric's 180 ns an element (about 0.97 s) on top of the node's
      own work scaled by the reference's (about 0.15 s): about 1.12 s a frame, over the full
      point's 1.02 s and inside the edge band's 1.28 s on every machine (the measured part would
      have to double), so the full point on the edge, the same in every grade. The lag section
      says what was modelled and the fix.
    output: {lag: ["Modelled: ", "Fix: assign an array.array('B')", "On the edge"]}
  bug_python_normals:
    why: >
      One SVD per voxel in a Python loop: about 5,000 voxels per frame is a few tenths of a
      second, which keeps up with one cloud a second, so the lag point is deserved (measured, not
      assumed: its CPU time scaled by the reference's, measured alike).
    output: {lag: ["its backlog stays flat"]}
  slow_dense_normals:
    why: >
      Slow but correct: one SVD per box-filtered point in a Python loop, about 10 s a 1280x720
      timing frame on an idle machine. Slowness is charged once, by the lag check: when its
      speed on the timing frames says every frame would not fit in the budget, it runs an even
      sample, and its planes, cylinders, labels and ROS output keep their points.
    scores: {lag: 0}
    output: {lag: [backlog grows]}
  bug_wallclock_throttle:
    why: >
      Skips clouds less than 0.75 s after the last one on time.time(). At 0.5x the bags deliver one
      a second, so under ROS it skips none; the worker's clock follows the simulated arrivals, so
      every frame is processed and nothing is lost.
    frames_ok: 6 of 6
    output: {stage_clouds: ["/pipeline/stage0_box: 6 of 6 clouds well-formed"]}
  bug_throttle_every_other:
    slow: false
    why: >
      Answers a cloud only 1.5 s after the last one it answered: at 0.5x it answers every
      other cloud and returns at once on the rest, as RViz would show (markers updated every
      other cloud). Fed again after a pause it answers those too, so they are skips to keep
      up: the lag point alone charges them (half of the clouds answered: half a point), and
      planes, cylinders and labels are judged on the frames it answered, in full.
    scores: {lag: 0.5}
    frames_ok: 6 of 6
    output:
      lag: ["skipped 1 of 2 timing clouds", "answers 51% of the clouds"]
      run: ["skipped 2 frames to keep up (rgbd_bag_2 1, 3)", "judged on the frames it answered"]
  bug_early_return:
    why: >
      Publishes nothing when under 300 points survive plane removal: all 4 rgbd_bag_0 frames
      (about 220 left), none of rgbd_bag_2 (about 700). Plane removal passes 4 of 8 frames (1.5);
      detection finds 12 of 16 cylinders with full precision: F1 0.857, 5 x 0.857 / 0.9 = 4.76.
      Nothing else is charged. Silent whenever those clouds come, they are not skips to keep
      up: they stay judged.
    bags: [rgbd_bag_0, rgbd_bag_2]
    scores: {plane_removal: 1.5, cylinder_f1: [4.75, 4.77]}
    output: {plane_removal: ["rgbd_bag_0 frame 0: no point cloud was published"]}
    not_output: {run: ["to keep up"], lag: [skipped]}
  bug_crash_on_detection:
    slow: false
    why: >
      AttributeError on every frame with a detection, after the stage clouds and before the
      markers. What was published before the error counts (plane removal, stage clouds); no marker
      ever goes out, so detection, labels, markers and the bonus are 0, and rgb_to_hsv is not
      credited without a cylinder to label. The run goes on: every frame is tried.
    scores: {cylinder_f1: 0, rgb_to_hsv: 0, color_labels: 0, markers: 0, pink: 0}
    frames_ok: 0 of 6
    output:
      plane_removal: ["4 of 4 frames pass"]
      cylinder_f1: [no attribute 'detections_seen']
      stage_clouds: ["/pipeline/stage1_no_planes: 6 of 6 clouds well-formed"]
  bug_red_pink:
    why: Pink labelled red. The bonus is 0; red, green and blue labels are unaffected.
    scores: {pink: 0}
    output: {pink: [labelled pink in 0]}
  bug_box_no_zmax:
    why: >
      No upper z bound: about 8,000 points beyond 2 m kept per frame, so the box-filter cloud is
      not the points inside the configured box. Later stages judge inside the box and are full.
    scores: {box_filter: 0}
  bug_no_voxel:
    why: >
      Every 6th point instead of a voxel grid: the voxel check fails; the rest still works.
    scores: {voxel_grid: 0}
  bug_ransac_walls:
    why: >
      No normal test and one plane only: in stress_wall the wall is the dominant plane and is
      removed while the floor stays, so both frames fail plane removal with the wall message. With
      the floor left in, the cylinder merges with it into one cluster and no cylinder is fitted, so
      detection, labels and markers are 0 too (a consequence the node really has), and
      rgb_to_hsv is not credited with no cylinder to label. The scene has no pink cylinder.
    bags: [stress_wall]
    scores: {plane_removal: 0, cylinder_f1: 0, rgb_to_hsv: 0, color_labels: 0, markers: 0, pink: 0}
    output: {plane_removal: [removed the wall instead of the floor]}
  bug_one_plane:
    why: >
      Only the largest plane is removed: in stress_table the table (or the floor) stays in
      /pipeline/stage1_no_planes, which is the stage judged (not the cylinder candidates that pass
      trivially). No pink cylinder in stress_table.
    bags: [stress_table]
    scores: {plane_removal: 0, pink: 0}
    output: {plane_removal: ["read /pipeline/stage1_no_planes", "table"]}
  # ------------------------------------------------------- structure and naming: cost nothing
  name_renamed:
    why: Renamed methods and config attribute; the box probe finds passthrough_filter.
    output: {box_filter: ["passthrough_filter("]}
  name_helpers:
    why: Extra and renamed helpers cost nothing.
  layout_module_functions:
    why: >
      No CylinderPipeline class: scene-level checks are unaffected and the method probes find the
      module-level functions.
    interpretations: {plane_removal: ["(normal, d, mask)"], cylinder_f1: ["(center, axis, radius, mask)"]}
  layout_standalone_script:
    why: The offline script beside the node is not the node; the node is graded.
    graded_file: cylinder_node.py
  layout_colcon:
    why: >
      Zipped colcon workspace; the node imports its own package as after colcon build.
    graded_file: src/my_pkg/my_pkg/cylinder_node.py
    interpretations: {plane_removal: ["(normal, d, mask)"]}
  name_topics:
    why: Stage clouds and markers on the student's own topic names.
    output:
      plane_removal: ["read /assignment1/stage1_no_planes"]
      cylinder_f1: [/student/cylinder_markers]
  label_colour_only:
    why: Labels only in the marker colour (CSS pink for pink); ns "cylinders" is not a label.
    output: {color_labels: ["read from the marker's colour"]}
  label_text_only:
    why: Labels only in TEXT markers next to grey cylinders.
    output: {color_labels: [text marker]}
  label_ns_only:
    why: Labels only in the grey cylinder markers' ns.
    output: {color_labels: ["read from the marker's ns"]}
  # ------------------------------------------------------ return conventions: read, cost nothing
  ret_plane_model_mask:
    why: >
      (model, mask) is read; scene-level scoring is untouched.
    interpretations: {plane_removal: ["(model(4,), mask)"]}
  ret_plane_points_mask:
    why: >
      (points_without_floor, mask) is read.
    interpretations: {plane_removal: ["(points_without_plane, mask)"]}
  ret_plane_none:
    why: None from the probe is read as "no plane found", information only.
    interpretations: {plane_removal: ["None (no plane found)"]}
    output: {plane_removal: [no plane]}
  ret_plane_unreadable:
    why: >
      An object of the student's own class cannot be read: it goes to the TA (review) with what
      it was, and plane removal is still scored from the published clouds (full), not zeroed.
    interpretations: {plane_removal: ["unreadable"]}
    review: ["find_plane_ransac return value", could not be read]
  ret_cyl_found_mask_axis:
    why: >
      (found, mask, axis) is read, the centre fitted to the returned inliers.
    interpretations: {cylinder_f1: ["(found, axis, mask)", centre fitted to the returned inliers]}
  ret_cyl_none:
    why: None from the probe is read as "no cylinder found", information only.
    interpretations: {cylinder_f1: ["None (no cylinder found)"]}
  ret_hsv_unit:
    why: H in [0, 1] is recognised and converted; full point.
    interpretations: {rgb_to_hsv: ["H in [0, 1] (scaled by 360)"]}
  ret_hsv_opencv:
    why: OpenCV's 8-bit scale (H 0-180, S and V 0-255) is recognised; full point.
    interpretations: {rgb_to_hsv: ["H in [0, 180] (OpenCV style, doubled), S and V in [0, 255]"]}
  # ---------------------------------------------- banned libraries: -5 once, the rest graded
  ban_open3d:
    slow: false
    why: Guarded top-level import (refused at run time); -5 once with static and run-time evidence.
    bags: [rgbd_bag_0]
    deduction: -5
    evidence: [{file: cylinder_node.py, text: import open3d as o3d}]
    scores: {pink: 0}
  ban_sklearn:
    why: In an unused function; the static scan finds it.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: from sklearn.cluster import DBSCAN}]
  ban_convexhull:
    why: scipy.spatial is allowed, ConvexHull is not; the import itself runs.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: ConvexHull}]
  ban_scipy_hierarchy:
    why: Guarded import of scipy.cluster.hierarchy.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: import scipy.cluster.hierarchy as sch}]
  ban_unguarded_import:
    why: >
      Unguarded (unused) import of a banned module at module level: the run-time guard refuses
      it, the worker imports the node again with a stand-in that fails only where the library
      is used, so the rest is graded; -5 once with the evidence.
    bags: [rgbd_bag_0]
    deduction: -5
    evidence: [{file: cylinder_node.py, text: import scipy.cluster.hierarchy}]
    scores: {pink: 0}
  ban_skimage_ransac:
    why: Guarded from-import of skimage.measure.ransac.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: from skimage.measure import ransac}]
  ban_pyransac3d:
    why: Guarded import of pyransac3d.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: import pyransac3d as pyrsc}]
  ban_cv2_alias:
    why: cv2 imported as cv (allowed for colour conversion); cv.findContours is not.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: cv.findContours}]
  ban_importlib:
    why: importlib.import_module("open" + "3d") resolved to open3d.
    deduction: -5
    evidence: [{file: cylinder_node.py, text: import_module}]
  ban_helper_only:
    why: A helper script the node never imports uses open3d; the TA is told, nothing is deducted.
    review: [tools/view_cloud.py]
