from seamgpt.cli import main

raise SystemExit(main())
