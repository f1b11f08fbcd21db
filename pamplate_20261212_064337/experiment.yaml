recorded_by: pamplate_bringup recorder (started on its own)
started: '2026-12-12T06:43:37+00:00'
note: 'no experiment_config given: node parameters and git revision unknown'
