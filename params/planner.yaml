# planner parameters: every one, at its default (agent_driver_planner::config::PlannerParams
# and the llm.* section are their one source; docs/planner.md has the table and explains
# the ablation switches; `agent_driver params-doc --check` fails when this file and the
# schema differ, and a name the planner does not declare here stops it at start-up).
planner:
  ros__parameters:
    reasoner: embedded            # embedded (offline, deterministic) | openai (llm.* below)
    text_frame: paper             # paper (x right, y forward) | rep103; must match tool_server
    sync:
      wait_ms: 300                # after a keyframe's first part, wait at most this for the rest
      max_pending: 16             # unreleased keyframes held at most
    queue:
      policy: queue               # queue: bounded, oldest dropped | skip: drop frames while busy
      size: 4
    deadlines:                    # per stage, milliseconds
      tools_ms: 1500              # with reasoner openai this includes the LLM's tool-choice calls: raise it (e.g. 20000)
      memory_ms: 1000
      reasoning_ms: 20000
      motion_ms: 20000
    services:
      call_timeout_ms: 500        # one CallTool / ListTools call
      memory_timeout_ms: 800      # one QueryMemory call
      retry_after_ms: 2000        # a failed service is skipped this long (in-process fallback)
    stages:                       # the paper's ablations: switch a stage off
      tools: true
      commonsense: true
      experience: true
      chain_of_thought: true
      task_plan: true
      reflection: true
    memory:
      top_k: 3
      rerank: false               # ask memory_service to re-rank with its LLM
    fallback:
      stop_decel: 2.0             # m/s^2 of the last-resort comfortable stop
    limits:                       # a motion plan beyond these is implausible (docs/planner.md, safety cascade)
      max_speed: 40.0
      max_accel: 4.0              # comfort band, m/s^2 (braking or accelerating)
      max_jerk: 10.0              # comfort band, m/s^3
      emergency_decel: 8.0        # m/s^2, the emergency stop only
      max_lateral_jump: 2.5
    reflection:
      cost: coupled               # coupled | reference (the paper's UniAD cost, each waypoint on its own)
      clearance_m: 4.0            # coupled: gap ahead the optimisation aims for, m
      track_lateral: 8.0          # coupled: weight of leaving the path sideways, 1/m^2 (brake before swerving)
      drivable_weight: 0.0        # coupled: repulsion of non-drivable map cells (0: off)
    embedded:
      experience_weight: 0.5      # weight of the retrieved path at score 1
      idm_headway: 1.4            # IDM time headway behind a leader, s
      idm_min_gap: 3.0            # IDM standstill gap, m
      experience_speed_mismatch: 2.0  # m/s of unexplained 3 s speed change that gates the experience's timing out
      experience_lateral_mismatch: 1.0  # m sideways at 3 s that gates the experience's path out on a clear way
      follow_speed_margin: 1.0  # m/s above a leader moving away the desired speed may rise to
      follow_max_speed: 20.0  # m/s, the desired speed behind a leader at most
    openai:                       # the openai reasoner (reasoner: openai)
      protocol: all_at_once       # all_at_once: every schema in one call, <= 4 calls a frame | per_module: the reference's YES/NO per module
      max_tool_calls: 6           # tool calls executed per frame at most
      constrained_motion: true    # waypoint grammar to llama.cpp / vLLM servers
      temperature: 0.0
    llm:                          # the endpoint (docs/llm.md); the key only from the variable api_key_env names
      base_url: http://127.0.0.1:8080/v1
      model: ""                   # required with reasoner: openai
      api_key_env: ""             # e.g. OPENAI_API_KEY
      flavor: auto                # auto | openai | vllm | llamacpp | ollama
      request_timeout_s: 30.0
      deadline_s: 60.0
      max_retries: 3
      backoff_initial_s: 0.5
      backoff_max_s: 8.0
      max_concurrency: 4
