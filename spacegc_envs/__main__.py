from spacegc_envs.cli import main

raise SystemExit(main())
