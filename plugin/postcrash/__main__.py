from postcrash.cli import entry

entry()
