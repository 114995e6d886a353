from granflow.cli import main

main()
