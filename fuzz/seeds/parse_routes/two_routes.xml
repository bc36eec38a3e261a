<?xml version="1.0" encoding="UTF-8"?>
<routes>
   <route id="0" town="Town01">
      <weather cloudiness="5.0" precipitation="0.0" sun_altitude_angle="70.0" />
      <waypoint pitch="0.0" roll="0.0" x="338.7" y="226.7" yaw="270.0" z="0.0" />
      <waypoint pitch="0.0" roll="0.0" x="321.9" y="194.6" yaw="180.0" z="0.0" />
   </route>
   <route id="a&amp;b" town="Town02">
      <waypoint x="1e2" y="-4.5" />
   </route>
</routes>
