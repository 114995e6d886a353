from granflow.entry import main

main()
