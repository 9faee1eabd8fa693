<?xml version='1.0' encoding='UTF-8'?>
<tracks level="easy" cellLength="10.00" gridSize="7" net="easy.net.xml">
  <track route="E3-straight" length="70.00" edges="E3_0 E3_1" lanes="E3_0_0 :J3_3_1_0 E3_1_0" laneStarts="0.00 31.90 38.10" laneLengths="31.90 6.20 31.90" cellStarts="0.00 10.00 20.00 30.00 40.00 50.00 60.00" />
  <track route="S3-straight" length="70.00" edges="S3_0 S3_1" lanes="S3_0_0 :J3_3_0_0 S3_1_0" laneStarts="0.00 31.90 38.10" laneLengths="31.90 6.20 31.90" cellStarts="0.00 10.00 20.00 30.00 40.00 50.00 60.00" />
</tracks>
