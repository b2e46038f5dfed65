# usage: python -m forcevision ingest format=gao2018|folder|video|video_csv|rosbag|stereo source=PATH out=PATH [key=value …]
# Ingest a raw recording into the store (see docs/data-format.md): read SOURCE in FORMAT, synchronise the
# force with the frames, write the store at OUT. The source is never modified.
format: ???          # gao2018 | folder | video | video_csv (a video + force CSV pair, no depth) | rosbag | stereo
source: ???          # the raw recording (folder, bag file, ROS 2 bag folder, video_csv: the video or its folder); only read
out: ???             # the store folder to write; may not lie inside source or contain it
sync:                # folder / video / video_csv / rosbag: pairing frames with force samples (gao2018 pairs by index)
  method: nearest    # nearest (closest sample) | linear (interpolated between the two bracketing samples)
  tolerance_ms: 10   # a frame without a force sample this close (2× for linear) is dropped
on_error: raise      # raise (stop at the first bad frame or row, naming it) | skip (drop it, count it)
rebias:              # subtract a sensor offset from the force: give at most one of the two
  rest_frames: null  # N → the mean force of the first N kept frames
  value: null        # [x, y, z] → this offset, in newtons
name: null           # the recording's name; null → the source folder's (gao2018: its id, e.g. 1-1)
view: null           # stored in the recording's meta (e.g. top, 2); used by data.split.method=by_meta
specimen: null       # stored in the recording's meta (e.g. liver, phantom)
video: null          # video: the video file in SOURCE when it holds several
show: true           # progress bar (drawn on a terminal only) and summary table on stdout; false: neither
quiet: false         # true (or FORCEVISION_QUIET=1): no progress bar, the summary table still printed
topics:              # rosbag: topic names
  rgb: null          # sensor_msgs/Image or CompressedImage (required for rosbag)
  depth: null        # sensor_msgs/Image 16UC1, mono16 or 32FC1 (required for rosbag)
  force: null        # geometry_msgs/WrenchStamped (required for rosbag)
  camera_info: null  # sensor_msgs/CameraInfo for the intrinsics (else intrinsics.* or SOURCE's camera.json)
  kinematics: null   # the robot's topics, dVRK-style: [/PSM1/measured_cp, /PSM1/measured_cv, /PSM1/jaw/measured_js, …]
                     #   (PoseStamped or TransformStamped; TwistStamped; JointState), several tools allowed
stamp: header        # rosbag: header (each message's header.stamp) | bag (the bag's receive time)
intrinsics:          # rosbag without a camera_info topic: the depth camera's pinhole intrinsics, in pixels
  fx: null
  fy: null
  cx: null
  cy: null
force_csv: null      # video_csv: the force CSV; null → <video stem>.csv beside the video, else the one .csv in SOURCE
                     #   folder: a force log other than force.csv (t_ns,fx,fy,fz), read with the options below
time_column: null    # video_csv, folder: the CSV's time column; null → the first of t_ns, stamp, field.header.stamp, %time,
                     #   time, timestamp, t, time_s, t_s, time_ms, … (case-insensitive)
time_unit: auto      # video_csv, folder: ns | us | ms | s | auto (a _ns/_us/_ms/_s name suffix, else Unix-time magnitude,
                     #   else the median row interval read as 0.1..100 ms; see docs/data-format.md)
force_columns: null  # video_csv, folder: [x, y, z] columns or one column (stored as z); null → fx/fy/fz, force_x/…,
                     #   field.wrench.force.x/… (ROS), or one of fz, force_z, force, f
video_start: null    # video_csv, folder with fps: the CSV-clock time of the first frame (CSV units) | csv_start
                     #   (null: the same)
fps: null            # video_csv: frame times = index / fps instead of the container's presentation times;
                     #   folder: instead of frames.csv
kinematics:          # the robot's kinematics log (any layout with frame times), resampled to them as robot state
  csv: null          # a CSV: a time column (as time_column/time_unit), per tool x,y,z (or psm1_x, …; several
                     #   tools), optional quaternion qx,qy,qz,qw or rotation r11..r33, optional jaw
  time_column: null  # null → detected as for the force CSV
  time_unit: auto    # ns | us | ms | s | auto
  tools: null        # [psm1, psm2] → those tools in that order; null → every tool the header names
  position_unit: auto  # m | mm | auto (from the positions' magnitude)
  max_gap_ms: null   # a frame farther than this from the log's samples has no state (an error); null → the reader's
  offset_ms: 0       # how far the log's clock runs ahead of the frames' (ms): frame t is read at t + offset_ms
  shaft_axis: -z     # the tool-frame axis from the tip up the shaft (dVRK: z points out of the tip → -z)
calibration: null    # a hand-eye calibration file: camera_from_robot (4×4) in JSON, YAML or OpenCV FileStorage,
                     #   optional intrinsics (K) and depth_scale
                     #   | estimate: registered from the tool tips found in the depth frames to the kinematics' tips
                     #   (RANSAC + Kabsch; forcevision/data/handeye.py), its residual and inliers in meta.json
estimate:            # calibration=estimate: the registration's options (null → its defaults)
  tip_radius: null   # m, the tool tip's radius (the located point is its sphere's centre); null → meta.tool_radius, else 5 mm
  kinematic_point: auto  # centre | bottom: which point of the tip the kinematics give; auto → bottom where
                     #   meta.state_frame says so (the synthetic benchmark), else centre
  inlier_mm: null    # RANSAC inlier distance (2 mm)
  min_frames: null   # fewer located frames than this: refused (30)
  max_residual_mm: null  # an RMS residual over inliers above this: refused (2 mm)
stereo:              # stereo: left/ + right/ frames (or left.mp4 + right.mp4) → depth by semi-global matching,
                     #   registered to the left camera (forcevision/data/stereo_depth.py, docs/data-format.md)
  calibration: null  # the stereo calibration (OpenCV FileStorage YAML: K1 D1 K2 D2 R T, image size);
                     #   null → SOURCE/stereo.yaml
  t_unit: auto       # T's unit: m | mm | auto (the file's T_unit, else |T| > 0.5 → mm)
  min_disparity: 0   # px: smallest disparity searched (the farthest depth, f·B / min_disparity)
  num_disparities: 64  # px searched above min_disparity, a multiple of 16 (the nearest depth: f·B / (min + num))
  depth_range: null  # [near, far] metres → min_disparity and num_disparities from f·B / depth (overrides both)
  block_size: 5      # px, odd: the matched block's side
  uniqueness_ratio: 10  # %: the best match must beat the second best by this margin, else invalid
  lr_check: full     # full (the right image matched too; both disparities must agree) | sgbm (its own check) | off
  lr_max_diff: 1     # px: the largest left-right disagreement accepted
  speckle_window: 100  # px: disparity blobs smaller than this are invalid (0: no speckle filter)
  speckle_range: 2   # px: the disparity variation allowed inside a blob
  pre_filter_cap: 31  # SGBM's clip of the prefiltered image derivative
  mode: hh           # hh (8 directions) | sgbm (5 directions, less memory) | 3way | hh4
  alpha: -1.0        # cv2.stereoRectify's free scaling: -1 its default, 0 valid pixels only, 1 all pixels

hydra:
  run:               # the store goes to out; this folder only holds the ingest.log of the run
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/ingest/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null  # no .hydra folder: the store's meta.json records what was ingested
  job:
    name: ingest
    chdir: false
  help:
    template: ${forcevision.help:ingest}
