# Static scan rules for Assignment 1 (banned libraries). A TA may edit this file.
#
# Each rule:
#   id        short name shown in reports (unique)
#   severity  banned -> the -5 "Banned Libraries" deduction; review -> shown to the TA, no deduction
#   message   plain words for the student
#   modules   the module and everything beneath it (import, from-import, attribute use via any alias)
#   allow     (optional) for a module that is only partly banned: importing the module itself is
#             fine, and so is any name directly beneath it matching one of these globs
#   names     (optional) exact dotted names (and anything beneath them), e.g. skimage.measure.ransac
#   ast_grep  (optional) ast-grep rules (a pattern string, or a mapping with pattern/kind/regex/has...)
#   guard     (optional) whether the run-time import guard blocks `modules`; by default true for
#             banned rules without an allow-list (the guard's list comes from here: one source)
#
# The first rule that matches a name wins, so put narrow rules before broad ones.
version: 1

rules:
  - id: open3d
    severity: banned
    message: >
      Open3D is a banned library in this assignment. Implement filtering, normals, RANSAC and
      clustering yourself with NumPy.
    modules: [open3d]

  - id: pcl
    severity: banned
    message: >
      PCL (python-pcl, pclpy) is a banned library in this assignment. Implement the point cloud
      processing yourself with NumPy.
    modules: [pcl, pclpy]

  - id: sklearn
    severity: banned
    message: >
      scikit-learn is a banned library in this assignment (no DBSCAN, KMeans, RANSACRegressor,
      NearestNeighbors). Write the clustering and fitting yourself with NumPy.
    modules: [sklearn]

  - id: scipy-cluster
    severity: banned
    message: >
      SciPy's clustering module (scipy.cluster) is banned. Write the Euclidean clustering
      yourself with NumPy.
    modules: [scipy.cluster]

  - id: scipy-spatial
    severity: banned
    message: >
      SciPy's spatial module is banned except the provided cKDTree (or KDTree) for neighbour
      search and scipy.spatial.transform. Distances, hulls and triangulations must be written
      in NumPy.
    modules: [scipy.spatial]
    allow: [cKDTree, KDTree, transform]

  - id: ransac-library
    severity: banned
    message: >
      Ready-made RANSAC is banned. Write the RANSAC loops for the plane and the cylinder
      yourself with NumPy.
    modules: [pyransac3d]
    names: [skimage.measure.ransac]

  # Showing images or reading files with OpenCV does no geometry; the TA takes a look instead.
  # Delete this rule to make these banned too.
  - id: opencv-display
    severity: review
    message: >
      OpenCV is only allowed for colour conversion and masking; this display/IO call is left
      to the TA to check.
    names:
      - cv2.imshow
      - cv2.waitKey
      - cv2.namedWindow
      - cv2.destroyAllWindows
      - cv2.destroyWindow
      - cv2.imread
      - cv2.imwrite
      - cv2.imdecode
      - cv2.imencode

  - id: opencv
    severity: banned
    message: >
      OpenCV is restricted to colour conversion (cvtColor) and basic masking (inRange, bitwise
      operations, threshold, split/merge). Other OpenCV functions (contours, k-means, ellipse
      fitting, solvePnPRansac, ...) are banned.
    modules: [cv2]
    allow:
      - cvtColor
      - "COLOR_*"
      - inRange
      - bitwise_and
      - bitwise_or
      - bitwise_not
      - bitwise_xor
      - split
      - merge
      - threshold
      - "THRESH_*"
      - error
      - __version__

  # Not in the deduction list, but against the "pure NumPy" rule: the TA decides.
  - id: scipy-other
    severity: review
    message: >
      Geometric logic and linear solvers must be written in NumPy; this SciPy module is left to
      the TA to check.
    modules: [scipy.optimize, scipy.linalg, scipy.ndimage, scipy.interpolate, scipy.stats]

  - id: other-geometry-library
    severity: review
    message: >
      This library can do point cloud processing, clustering or RANSAC for you; the TA will
      check how it is used.
    modules: [pyntcloud, trimesh, pyvista, pymeshlab, hdbscan, pytorch3d, torch_cluster, skimage.measure.fit]

  - id: pip-install
    severity: review
    message: >
      Installing packages from inside the node is not allowed; the TA will check this call.
    ast_grep:
      - all:
          - kind: call
          - regex: "^(subprocess\\.|os\\.system|os\\.popen)"
          - has: {kind: string, regex: "\\bpip\\b", stopBy: end}

# Dynamic imports and code run from strings. Always shown to the TA; when the module name is a
# string the scan can work out (a literal, "a" + "b", or a constant) and it falls under a banned
# rule above, the finding is that rule's, with severity banned.
dynamic:
  - id: dynamic-import
    kind: import
    severity: review
    message: >
      A module is imported by name at run time; the TA will check which one.
    calls:
      - importlib.import_module
      - importlib.__import__
      - __import__
      - builtins.__import__
      - __builtins__.__import__
      - runpy.run_module
      - importlib.util.find_spec
      - pkgutil.get_loader

  - id: dynamic-code
    kind: code
    severity: review
    message: >
      Code is run from a string (exec, eval or compile); the TA will check what it does.
    calls: [exec, eval, compile, builtins.exec, builtins.eval, builtins.compile]

  - id: dynamic-getattr
    kind: getattr
    severity: review
    message: >
      A function of a restricted library is looked up by a computed name; the TA will check
      which one.
    calls: [getattr, builtins.getattr]
