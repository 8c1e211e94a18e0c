# @package _global_
# paper8: the paper's 8 degrees of freedom (mocap_torch/body/urdf/paper8.urdf).
body:
  name: paper8
  height: null
  # the body-shape fit's leg factor moves the trunk against it, the stature kept: paper8 has no arms, and
  # nothing else in its silhouettes tells where the hips sit between the soles and the top of the head; on
  # the accuracy suite's three paper8 scenes, over three draws, MPJPE 138 -> 112 mm (the full body, whose
  # shoulders and arms place its trunk, went 142 -> 158 with it, and keeps none; see the README)
  shape_trade: trunk
  # its girth fitted with its legs: with the floor shadow out of the silhouettes (observe.background_method=shadow),
  # on the suite's three paper8 scenes over three draws MPJPE 119 -> 103 mm (112 for neither); the fit takes it to
  # its bound, 1.2, on 9 of 12 runs, the default scene's (true girth 1) too: paper8 has no arms, whose pixels a
  # wider trunk and legs cover. The full body, which has them, went 143 -> 146 with it, and fits none (README)
  shape_groups: [thigh+shin, girth]
filter:
  # Its legs have two degrees of freedom each, which the limb lattice (filter.limb_search) already
  # covers; candidates aimed at the visual hull's feet made its three judged scenes of the accuracy
  # suite worse in each of three variants measured (see the README, "Accuracy").
  hull_search: 0
