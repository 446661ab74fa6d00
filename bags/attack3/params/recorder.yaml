/**:
  ros__parameters:
    output: /tmp/rec/attack3/bag
