"""Resistive force theory (RFT) for the scoop and the least-resistance scoop path (paper section III-C).

- `model`: the tool as plates from the object database, two stress laws (Li, Zhang & Goldman 2013; the paper's
  Zhang & Goldman 2014 form), force, moment and work along a pose trajectory.
- `calibration`: the robot calibrates the laws itself: straight drags through the bed read with the wrist F/T,
  least-squares fit, `rft_calibration.json`.
- `path`: the least-resistance path: pitch offsets at K waypoints minimising the RFT work under a filling
  constraint (SLSQP), and its plot.

Robot side: nothing here imports the twin; the robot is reached through a gymnasium env passed in.
"""
