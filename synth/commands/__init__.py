"""One module per `synth` subcommand: add_arguments(parser) and run(args)."""
