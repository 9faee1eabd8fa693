<?xml version='1.0' encoding='UTF-8'?>
<routes>
  <vType id="car" length="5.00" width="1.80" minGap="0.00" accel="100.00" decel="100.00" emergencyDecel="100.00" apparentDecel="100.00" maxSpeed="50.00" sigma="0.00" speedFactor="1.00" speedDev="0.00" />
  <route id="E4-straight" edges="E4_0 E4_1 E4_2 E4_3 E4_4" />
  <route id="E4-right@S3" edges="E4_0 S3_2 S3_3 S3_4" />
  <route id="E4-left@N4" edges="E4_0 E4_1 N4_3 N4_4" />
  <route id="E4-right@S10" edges="E4_0 E4_1 E4_2 S10_2 S10_3 S10_4" />
  <route id="E4-left@N11" edges="E4_0 E4_1 E4_2 E4_3 N11_3 N11_4" />
  <route id="W3-straight" edges="W3_0 W3_1 W3_2 W3_3 W3_4" />
  <route id="W3-right@N11" edges="W3_0 N11_4" />
  <route id="W3-left@S10" edges="W3_0 W3_1 S10_1 S10_2 S10_3 S10_4" />
  <route id="W3-right@N4" edges="W3_0 W3_1 W3_2 N4_4" />
  <route id="W3-left@S3" edges="W3_0 W3_1 W3_2 W3_3 S3_1 S3_2 S3_3 S3_4" />
  <route id="E11-straight" edges="E11_0 E11_1 E11_2 E11_3 E11_4" />
  <route id="E11-right@S3" edges="E11_0 S3_4" />
  <route id="E11-left@N4" edges="E11_0 E11_1 N4_1 N4_2 N4_3 N4_4" />
  <route id="E11-right@S10" edges="E11_0 E11_1 E11_2 S10_4" />
  <route id="E11-left@N11" edges="E11_0 E11_1 E11_2 E11_3 N11_1 N11_2 N11_3 N11_4" />
  <route id="W10-straight" edges="W10_0 W10_1 W10_2 W10_3 W10_4" />
  <route id="W10-right@N11" edges="W10_0 N11_2 N11_3 N11_4" />
  <route id="W10-left@S10" edges="W10_0 W10_1 S10_3 S10_4" />
  <route id="W10-right@N4" edges="W10_0 W10_1 W10_2 N4_2 N4_3 N4_4" />
  <route id="W10-left@S3" edges="W10_0 W10_1 W10_2 W10_3 S3_3 S3_4" />
  <route id="S3-straight" edges="S3_0 S3_1 S3_2 S3_3 S3_4" />
  <route id="S3-right@W3" edges="S3_0 W3_4" />
  <route id="S3-left@E4" edges="S3_0 S3_1 E4_1 E4_2 E4_3 E4_4" />
  <route id="S3-right@W10" edges="S3_0 S3_1 S3_2 W10_4" />
  <route id="S3-left@E11" edges="S3_0 S3_1 S3_2 S3_3 E11_1 E11_2 E11_3 E11_4" />
  <route id="N4-straight" edges="N4_0 N4_1 N4_2 N4_3 N4_4" />
  <route id="N4-right@E11" edges="N4_0 E11_2 E11_3 E11_4" />
  <route id="N4-left@W10" edges="N4_0 N4_1 W10_3 W10_4" />
  <route id="N4-right@E4" edges="N4_0 N4_1 N4_2 E4_2 E4_3 E4_4" />
  <route id="N4-left@W3" edges="N4_0 N4_1 N4_2 N4_3 W3_3 W3_4" />
  <route id="S10-straight" edges="S10_0 S10_1 S10_2 S10_3 S10_4" />
  <route id="S10-right@W3" edges="S10_0 W3_2 W3_3 W3_4" />
  <route id="S10-left@E4" edges="S10_0 S10_1 E4_3 E4_4" />
  <route id="S10-right@W10" edges="S10_0 S10_1 S10_2 W10_2 W10_3 W10_4" />
  <route id="S10-left@E11" edges="S10_0 S10_1 S10_2 S10_3 E11_3 E11_4" />
  <route id="N11-straight" edges="N11_0 N11_1 N11_2 N11_3 N11_4" />
  <route id="N11-right@E11" edges="N11_0 E11_4" />
  <route id="N11-left@W10" edges="N11_0 N11_1 W10_1 W10_2 W10_3 W10_4" />
  <route id="N11-right@E4" edges="N11_0 N11_1 N11_2 E4_4" />
  <route id="N11-left@W3" edges="N11_0 N11_1 N11_2 N11_3 W3_1 W3_2 W3_3 W3_4" />
</routes>
