/**:
  ros__parameters:
    output: /tmp/rec/default/bag
