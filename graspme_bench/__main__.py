from graspme_bench.cli import main

main()
