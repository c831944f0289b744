"""Text to model IR: the lark grammar (genmodel.lark), parsing and lowering."""
