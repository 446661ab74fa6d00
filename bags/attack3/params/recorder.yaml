/**:
  ros__parameters:
    output: /tmp/bagrec/attack3/bag
