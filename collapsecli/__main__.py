from collapsecli.cli.app import main

main()
