# @package _global_
# paper8: the paper's 8 degrees of freedom (mocap_torch/body/urdf/paper8.urdf).
body:
  name: paper8
  height: null
filter:
  # Its legs have two degrees of freedom each, which the limb lattice (filter.limb_search) already
  # covers; candidates aimed at the visual hull's feet made its three judged scenes of the accuracy
  # suite worse in each of three variants measured (see the README, "Accuracy").
  hull_search: 0
