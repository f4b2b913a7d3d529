# Parameters of memory_service (see docs/memory.md for every parameter).
# Run: memory_service --ros-args --params-file params/memory_service.yaml
memory_service:
  ros__parameters:
    store_path: memory/experience.sqlite
    create_if_missing: false
    history_dim: 10
    commonsense:
      dir: params/commonsense
      sets: [default]
      from_context: true
    search:
      top_k: 3
      max_top_k: 32
      weights: [1.0, 10.0, 1.0]   # ego, goal, history (the paper's)
      standardize: false
    rerank:
      enabled: true
      deadline_s: 10.0
    llm:
      base_url: http://127.0.0.1:8080/v1
      model: smollm2
      flavor: auto
      request_timeout_s: 8.0
      deadline_s: 10.0
      max_retries: 1
