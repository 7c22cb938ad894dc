from cullreplant.cli import main

raise SystemExit(main())
