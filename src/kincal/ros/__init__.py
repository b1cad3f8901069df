"""Live data acquisition on ROS 1 (paper sec. 5.1, Fig. 10) and its simulated peers.

* :mod:`kincal.ros.acquire` - the ``acquire`` node: shows the measured end-effector pose beside
  the target fixture slot and records dataset rows on a key press or a ``std_srvs/Trigger``
  call;
* :mod:`kincal.ros.sim_nodes` - a simulated ARIA driver and a simulated motion-capture node;
* :mod:`kincal.ros.simulate` - the numpy motion profiles behind them (no ROS needed).

Only the node modules import ``rospy`` (Debian's ``python3-rospy``); importing this package
does not.
"""
