# Rule sets for regional traffic conventions. They have no context keywords: name
# them in the `commonsense.sets` parameter for the region the vehicle drives in.
sets:
  left_hand_traffic:
    title: Left-hand traffic
    rules:
      - Traffic keeps to the left; drive in the left-most lane unless overtaking.
      - Overtake on the right-hand side of the vehicle being passed.
      - Circulate clockwise in roundabouts.
