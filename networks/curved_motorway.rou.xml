<?xml version="1.0" encoding="UTF-8"?>
<!-- Motorway traffic on the curved motorway, 3900 veh/h over the three lanes, cars and trucks with
     spread speeds, some of them leaving at the exit; the ego in the middle lane at 30 m/s.
     Lane 0 is the rightmost. -->
<routes>
    <vType id="car" vClass="passenger" length="4.5" width="1.8" accel="2.6" decel="4.5"
           emergencyDecel="9.0" sigma="0.5" tau="1.2" speedFactor="normc(1.0,0.1,0.7,1.3)"
           latAlignment="center" maxSpeedLat="1.0" lcSublane="1.0"/>
    <vType id="truck" vClass="truck" length="12.0" width="2.5" accel="1.1" decel="4.0"
           emergencyDecel="7.0" sigma="0.5" tau="1.5" maxSpeed="25.0"
           speedFactor="normc(1.0,0.05,0.8,1.2)" latAlignment="center" maxSpeedLat="0.6"/>
    <!-- The ego: 30 m/s, no speed spread, stays in its lane until the impact. -->
    <vType id="ego_car" vClass="passenger" length="4.5" width="1.8" accel="2.6" decel="4.5"
           emergencyDecel="9.0" sigma="0.0" tau="1.2" maxSpeed="30.0" speedFactor="1.0"
           latAlignment="center" lcKeepRight="0" lcSpeedGain="0" lcStrategic="-1" color="1,0,0"/>
    <route id="through" edges="approach bend_left s_right_a s_right_b kinks before_exit bend_right
                               bend_left_tight east_straight"/>
    <route id="leaving" edges="approach bend_left s_right_a s_right_b kinks before_exit exit_ramp"/>
    <flow id="car_r" type="car" route="through" begin="0" end="3600" vehsPerHour="800"
          departLane="0" departSpeed="max" departPos="base"/>
    <flow id="truck_r" type="truck" route="through" begin="0" end="3600" vehsPerHour="250"
          departLane="0" departSpeed="max" departPos="base"/>
    <flow id="car_exit" type="car" route="leaving" begin="0" end="3600" vehsPerHour="250"
          departLane="0" departSpeed="max" departPos="base"/>
    <flow id="car_m" type="car" route="through" begin="0" end="3600" vehsPerHour="1250"
          departLane="1" departSpeed="max" departPos="base"/>
    <flow id="truck_m" type="truck" route="through" begin="0" end="3600" vehsPerHour="50"
          departLane="1" departSpeed="max" departPos="base"/>
    <flow id="car_l" type="car" route="through" begin="0" end="3600" vehsPerHour="1300"
          departLane="2" departSpeed="max" departPos="base"/>
    <vehicle id="ego" type="ego_car" route="through" depart="100.0" departLane="1"
             departSpeed="30.0" departPos="base"/>
</routes>
