# Parameters of memory_service: every one (agent_driver_memory::MemoryServiceParams and the
# llm.* section are their one source; docs/memory.md has the table, and
# `agent_driver params-doc --check` fails when this file and the schema differ). Values
# that differ from the defaults on purpose (the launch's re-ranking LLM) are listed in the
# check: rerank.enabled, llm.model, llm.request_timeout_s, llm.deadline_s, llm.max_retries.
# Run: memory_service --ros-args --params-file params/memory_service.yaml
# No paths here, so the file works from any directory (ros2 launch, agent_driver launch):
#   store_path defaults to $ROS_HOME/agent_driver/experience.sqlite (ROS_HOME: ~/.ros),
#     created empty on first start; give -p store_path:=FILE for another store
#     (a relative FILE is relative to the working directory).
#   commonsense.dir defaults to the package's params/commonsense (share/agent_driver
#     of the install, or the checkout the executable was built in).
memory_service:
  ros__parameters:
    create_if_missing: false      # for a given store_path; the default store is always created
    history_dim: 10
    commonsense:
      sets: [default]
      from_context: true
    search:
      top_k: 3
      max_top_k: 32
      weights: [1.0, 10.0, 1.0]   # ego, goal, history (the paper's)
      standardize: false
    rerank:
      enabled: true               # default false
      deadline_s: 10.0
    llm:
      base_url: http://127.0.0.1:8080/v1
      model: smollm2              # default ""
      api_key_env: ""
      flavor: auto
      request_timeout_s: 8.0      # default 30.0
      deadline_s: 10.0            # default 60.0
      max_retries: 1              # default 3
      backoff_initial_s: 0.5
      backoff_max_s: 8.0
      max_concurrency: 4
