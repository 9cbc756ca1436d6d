"""A vessel's logs in, episodes out (docs/logs.md).

* :mod:`asv.logs.frames`: the ENU/FLU (REP 103/105) and NED/FRD conventions against the
  project's world and body frames, in one place;
* :mod:`asv.logs.rosbag_io`: bounded reading and writing of odometry and commanded wrench as
  rosbag2 (sqlite3 or MCAP) through ``rosbags``;
* :mod:`asv.logs.importer`: logs -> demonstrations (``asvdock import``);
* :mod:`asv.logs.sample`: the sample log (``asvdock sample-log``);
* :mod:`asv.logs.mcap_out`: episodes -> MCAP with Foxglove schemas (``dock --mcap``,
  ``bench --mcap-dir``);
* :mod:`asv.logs.cli`: the two commands.
"""
