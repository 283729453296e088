# run: sine100 fb
# expect: actuator.reading | rigid_once
drive_plant:
  ros__parameters:
    actuator:
      reading: printed
