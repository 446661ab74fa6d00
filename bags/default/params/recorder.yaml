/**:
  ros__parameters:
    output: /tmp/bagrec/default/bag
