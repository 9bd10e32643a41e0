from server.bench.run import main

raise SystemExit(main())
