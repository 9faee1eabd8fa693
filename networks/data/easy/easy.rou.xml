<?xml version='1.0' encoding='UTF-8'?>
<routes>
  <vType id="car" length="5.00" width="1.80" minGap="0.00" accel="100.00" decel="100.00" emergencyDecel="100.00" apparentDecel="100.00" maxSpeed="50.00" sigma="0.00" speedFactor="1.00" speedDev="0.00" />
  <route id="E3-straight" edges="E3_0 E3_1" />
  <route id="S3-straight" edges="S3_0 S3_1" />
</routes>
