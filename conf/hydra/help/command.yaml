# The --help of a deep-irl command other than deep-irl-train: its own settings, no config groups
# (the training groups share this config folder but are not this command's). Each command's YAML
# sets hydra.help.app_name and hydra.help.header.
app_name: ${hydra.job.name}
header: |
  ${hydra.help.app_name}
footer: |
  Give a setting as key=value (a setting that is not listed above is refused). Paths are relative
  to the current directory; pkg://datasets/<name>.npz names a shipped dataset. --cfg job prints
  the composed settings, --hydra-help Hydra's own flags. python -m deep_irl lists the commands.
template: |
  ${hydra.help.header}
  == Settings ==

  $CONFIG
  ${hydra.help.footer}
