from genfit.cli import main

main()
