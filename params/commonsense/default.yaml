# Commonsense memory: the rules that hold in every scenario.
#
# A file holds one or more named rule sets under `sets:`. Which sets a query gets is
# chosen by the memory_service parameter `commonsense.sets`, by the query's own
# `commonsense_sets`, and (when `commonsense.from_context` is true) by the
# `context_keywords` of a set appearing in the query's scenario text.
# Edit freely; a malformed file stops memory_service at start-up, naming file and line.
sets:
  default:
    title: Traffic rules
    # The five rules of the Agent-Driver paper, in our own words.
    rules:
      - Never collide with another road user or with any object.
      - Keep the vehicle on drivable road surface at all times.
      - Do not plan through regions that are occupied now or predicted to be occupied.
      - Take the ego vehicle's current state and its recent trajectory into account when planning.
      - Keep a safe gap to whatever is ahead of the ego vehicle.
