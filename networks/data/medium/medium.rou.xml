<?xml version='1.0' encoding='UTF-8'?>
<routes>
  <vType id="car" length="5.00" width="1.80" minGap="0.00" accel="100.00" decel="100.00" emergencyDecel="100.00" apparentDecel="100.00" maxSpeed="50.00" sigma="0.00" speedFactor="1.00" speedDev="0.00" />
  <route id="E7-straight" edges="E7_0 E7_1 E7_2" />
  <route id="E7-right@S6" edges="E7_0 S6_2" />
  <route id="E7-left@N7" edges="E7_0 E7_1 N7_1 N7_2" />
  <route id="W6-straight" edges="W6_0 W6_1 W6_2" />
  <route id="W6-right@N7" edges="W6_0 N7_2" />
  <route id="W6-left@S6" edges="W6_0 W6_1 S6_1 S6_2" />
  <route id="S6-straight" edges="S6_0 S6_1 S6_2" />
  <route id="S6-right@W6" edges="S6_0 W6_2" />
  <route id="S6-left@E7" edges="S6_0 S6_1 E7_1 E7_2" />
  <route id="N7-straight" edges="N7_0 N7_1 N7_2" />
  <route id="N7-right@E7" edges="N7_0 E7_2" />
  <route id="N7-left@W6" edges="N7_0 N7_1 W6_1 W6_2" />
</routes>
