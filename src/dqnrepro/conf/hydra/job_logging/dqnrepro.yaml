# A job's log, train.log in its folder: what the job says (dqnrepro.console: its start, each agent's end,
# its result, warnings and errors) and its libraries' INFO lines, with times. Nothing more on the screen
# than without it: the console prints stay prints (no second copy through a console handler). The file is
# opened once the job is accepted (dqnrepro.console.JobLog holds the lines until then): a refused job
# writes no log.
version: 1
formatters:
  timed:
    format: "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"
handlers:
  file:
    class: dqnrepro.console.JobLog
    formatter: timed
root:
  level: INFO
  handlers: [file]
disable_existing_loggers: false
