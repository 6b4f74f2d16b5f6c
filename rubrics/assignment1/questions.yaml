# Oral-checkoff question bank for Assignment 1.
#
# Each template is filled from facts the grader read off the submission's code (ast-grep) and
# from its run. A template is used only when every name in `needs` has a value; `{name}` in
# `ask`/`listen` is replaced by that value. `refs` name the code places the question is about
# (shown with their lines on the sheet). `each` repeats a template per item of a list fact.
# Templates are tried in `priority` order (lower first); 8 to 12 questions end up on a sheet.
version: 1
min_questions: 8
max_questions: 12

questions:
  - id: crash
    topic: Code flow
    priority: 1
    needs: [crash_message, crash_line, crash_text]
    refs: [crash]
    ask: >-
      On {crash_where} your node raised `{crash_message}` at line {crash_line}
      (`{crash_text}`). What was the value that broke it, and what should the code do
      with such a frame instead?
    listen: Names the variable and the input that caused it; proposes a guard or a fix.

  - id: banned_library
    topic: Integrity
    priority: 2
    needs: [banned_line, banned_text]
    refs: [banned]
    ask: >-
      Line {banned_line} uses `{banned_text}`, which the assignment bans. What does that call
      do for you, and how would you write the same step with NumPy only?
    listen: Explains the algorithm the library call hides (RANSAC loop, clustering), not just the API.

  - id: plane_ransac_probability
    topic: Plane segmentation
    priority: 3
    needs: [plane_iters, plane_iter_line, plane_iter_text, plane_inlier_ratio, plane_p_success]
    refs: [plane_iter]
    ask: >-
      Your plane RANSAC draws {plane_iters} samples of 3 points (line {plane_iter_line}:
      `{plane_iter_text}`). On the graded frames about {plane_inlier_ratio} of the points in
      your box are floor. What is the probability that at least one sample is all floor, and how
      many iterations would you need for 99.9%?
    listen: "1 - (1 - w^3)^k = {plane_p_success}; k = log(0.001) / log(1 - w^3) = {plane_iters_999}."

  - id: plane_threshold
    topic: Plane segmentation
    priority: 6
    needs: [plane_thr_name, plane_thr_value, plane_thr_line, plane_thr_text]
    refs: [plane_thr]
    ask: >-
      Line {plane_thr_line} sets the plane inlier distance `{plane_thr_text}`. The OAK-D's depth
      noise grows roughly with z²: what happens to floor points at 3 m with this threshold, and to
      the bottom of a cylinder standing on the floor?
    listen: Far floor points fall outside the band and survive; too wide a band eats the cylinder's base.

  - id: normal_angle
    topic: Plane segmentation
    priority: 7
    needs: [normal_thresh, normal_thresh_line, normal_thresh_text, normal_thresh_deg]
    refs: [normal_thresh]
    ask: >-
      Line {normal_thresh_line} (`{normal_thresh_text}`) sets {normal_thresh}; read as the
      cosine of an angle to a normal, that is {normal_thresh_deg}°. How does your code use it,
      why is the floor's normal along y in oakd_rgb_camera_optical_frame, and what does it do
      with a wall?
    listen: "Optical frame: x right, y down, z forward; |n·y| ≥ {normal_thresh} rejects walls (n along x or z)."

  - id: cylinder_ransac_probability
    topic: Cylinder detection
    priority: 4
    needs: [cyl_iters, cyl_iter_line, cyl_iter_text, cyl_inlier_ratio, cyl_p_success]
    refs: [cyl_iter]
    ask: >-
      Your cylinder RANSAC samples 2 points with their normals {cyl_iters} times (line
      {cyl_iter_line}: `{cyl_iter_text}`). After plane removal about {cyl_inlier_ratio} of the
      remaining points belong to one cylinder. What is the chance a sample pair lies on it, and
      is {cyl_iters} enough?
    listen: "1 - (1 - w^2)^k = {cyl_p_success}; clustering first raises w a lot."

  - id: axis
    topic: Cylinder detection
    priority: 5
    needs: [axis_line, axis_text]
    refs: [axis]
    ask: >-
      Line {axis_line} computes your axis: `{axis_text}`. Why is the cross product of two surface
      normals of a cylinder along its axis? What happens when the two normals are nearly
      parallel, and where does your code deal with that?
    listen: Both normals are perpendicular to the axis; parallel normals give a near-zero, noisy cross product that must be rejected.

  - id: center
    topic: Cylinder detection
    priority: 8
    needs: [center_line, center_text]
    refs: [center]
    ask: >-
      Line {center_line} sets the cylinder's centre: `{center_text}`. {center_bias} Where is the
      axis relative to the points you sampled, and how do you get from a surface point to it?
    listen: Step one radius inward along the (camera-facing) normal; the mean of visible points is biased toward the camera by about 2r/π.

  - id: hue_thresholds
    topic: Semantic labelling
    priority: 5
    needs: [hue_line, hue_text, hue_color, hue_measured]  # hue_band may be "": asked without it
    refs: [hue]
    ask: >-
      The {hue_color} cylinder's points have a mean hue of {hue_measured} (S {sat_measured}, V
      {val_measured}). {hue_band} Why did you put the thresholds where they are, and what
      would a red cylinder whose hue is near 340° do in your code?
    listen: Real colours are washed out; red sits near magenta (H 335–342, S ≈ 0.2), so a red band around 0° alone misses it.

  - id: cv2_hue_range
    topic: Semantic labelling
    priority: 5
    needs: [cv2_line, cv2_text]
    refs: [cv2]
    ask: >-
      Line {cv2_line} converts with OpenCV: `{cv2_text}`. For 8-bit images OpenCV's hue runs
      0–179, not 0–360. Which range do your thresholds assume, and how did you check?
    listen: Knows the factor 2 for uint8 (and 0–360 for float32 input).

  - id: voxel_colour
    topic: Preprocessing
    priority: 6
    needs: [voxel_line, voxel_text, voxel_how]
    refs: [voxel]
    ask: >-
      Your voxel grid {voxel_how} (line {voxel_line}: `{voxel_text}`). Walk me through how
      each output point and its colour are computed from the points in one voxel. Why average
      rather than keep one point?
    listen: Keys from floor(p / voxel_size), np.unique with return_inverse, per-key sums / counts; averaging reduces depth and colour noise.

  - id: voxel_stub
    topic: Preprocessing
    priority: 4
    needs: [voxel_stub_line, voxel_stub_text]
    refs: [voxel_stub]
    ask: >-
      `{voxel_stub_text}` (line {voxel_stub_line}) is still the skeleton's stub. How would you
      downsample with np.unique, and what voxel size would you choose for a 2 m box?
    listen: floor(p / v) keys, unique with return_inverse, averages; 2–3 cm leaves a few thousand points.

  - id: box_limits
    topic: Preprocessing
    priority: 6
    needs: [box_min, box_max, box_line, box_text]
    refs: [box_min, box_max]
    ask: >-
      Your box is min {box_min}, max {box_max} (line {box_line}: `{box_text}`). In
      oakd_rgb_camera_optical_frame, what does each limit cut away — which one removes points
      far ahead, which one the ceiling, and does your y range keep the floor?
    listen: "x right, y down, z forward: z max {box_zmax} m is the depth cut, y max {box_ymax} m is below the camera (floor side), y min {box_ymin} m above it."

  - id: python_loop
    topic: Performance
    priority: 3
    each: loops
    needs: [loop_line, loop_text, loop_over]
    refs: [loop]
    ask: >-
      Line {loop_line} loops over `{loop_over}` in Python: `{loop_text}`. How many iterations is
      that on one frame, about how long does it take, and how would you write it with NumPy?
    listen: Estimates ~10^5 points at 1 µs+ each; names broadcasting / np.where / bincount.

  - id: lag
    topic: Preprocessing
    priority: 7
    needs: [lag_median_ms, lag_period_s, lag_processed]
    refs: [callback]
    ask: >-
      Your callback took a median {lag_median_ms} ms per full-resolution frame; at --rate 0.5 a
      cloud arrives every {lag_period_s} s and your node kept up with {lag_processed} of them.
      Which stage of {callback_name} (lines {callback_span}) costs the most, and how do you know?
    listen: Points at the stage (decoding, normals, RANSAC) and how they measured it.

  - id: failed_frame
    topic: Results
    priority: 4
    needs: [fail_where, fail_what, fail_fn_line, fail_fn_text]
    refs: [fail_fn]
    ask: >-
      On {fail_where} the grader saw: {fail_what}. Starting at `{fail_fn_text}` (line
      {fail_fn_line}), what did your pipeline do on that frame, and why?
    listen: Reasons from the code (thresholds, early returns, cluster sizes) to the outcome.

  - id: stub
    topic: Code map
    priority: 5
    each: stubs
    needs: [stub_name, stub_line, stub_text]
    refs: [stub]
    ask: >-
      `{stub_text}` (line {stub_line}) is left as `pass`. What should it return, and which later
      stage depends on it?
    listen: Knows the data flow even where the code is missing.

  - id: never_called
    topic: Code map
    priority: 8
    each: uncalled
    needs: [uncalled_name, uncalled_line, uncalled_text]
    refs: [uncalled]
    ask: >-
      `{uncalled_text}` (line {uncalled_line}) is never called anywhere in your code. Is it
      dead code, or is something else doing its job?
    listen: Can say which function actually does that step.

  - id: kdtree
    topic: Cylinder detection
    priority: 9
    needs: [kdtree_line, kdtree_text]
    refs: [kdtree]
    ask: >-
      Line {kdtree_line} uses a KD-tree: `{kdtree_text}`. What does the query return, and what
      does the number of neighbours do to your normals on a 5.5 cm cylinder?
    listen: k nearest indices; too many neighbours straddle the cylinder and the floor and bend the normals.

  - id: callback_flow
    topic: Code flow
    priority: 10
    needs: [callback_name, callback_span, callback_line, callback_text]
    refs: [callback]
    ask: >-
      Walk me through `{callback_text}` (lines {callback_span}): in which order are the stages
      called, which topics does it publish, and in which frame_id?
    listen: Names the stages in order and the input's frame_id (oakd_rgb_camera_optical_frame).

  - id: walkthrough
    topic: Code map
    priority: 20
    each: walk
    needs: [walk_name, walk_span, walk_line, walk_text, walk_title]
    refs: [walk]
    ask: >-
      Explain your {walk_title}, `{walk_text}` (lines {walk_span}): its inputs, its output,
      and the one line you would change first if it failed.
    listen: Describes shapes of the arrays in and out; points to a concrete line.
