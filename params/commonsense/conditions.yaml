# Rule sets for particular driving conditions. They apply when named in the
# `commonsense.sets` parameter or in a query, or when one of their
# `context_keywords` occurs (whole words, any case) in the query's scenario text.
sets:
  night:
    title: Driving at night
    context_keywords: [night, dark, darkness, low light]
    rules:
      - Pedestrians, cyclists and unlit objects are seen late; keep the stopping distance within the lit range.
      - Expect detections far ahead to be less reliable than in daylight and leave extra margin.
  rain:
    title: Driving in rain
    context_keywords: [rain, raining, wet road, drizzle]
    rules:
      - A wet road roughly doubles the braking distance; increase the gap to the vehicle ahead.
      - Avoid hard braking and sharp steering, which can make the tyres lose grip.
  school_zone:
    title: School zone
    context_keywords: [school zone, school]
    rules:
      - Keep well below the usual speed; children may step onto the road without looking.
      - Stop for crossing guards and for children waiting at a crossing.
