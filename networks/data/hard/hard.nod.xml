<?xml version='1.0' encoding='UTF-8'?>
<nodes>
  <node id="J3_3" x="35.00" y="115.00" type="priority" />
  <node id="J3_4" x="45.00" y="115.00" type="priority" />
  <node id="J3_10" x="105.00" y="115.00" type="priority" />
  <node id="J3_11" x="115.00" y="115.00" type="priority" />
  <node id="J4_3" x="35.00" y="105.00" type="priority" />
  <node id="J4_4" x="45.00" y="105.00" type="priority" />
  <node id="J4_10" x="105.00" y="105.00" type="priority" />
  <node id="J4_11" x="115.00" y="105.00" type="priority" />
  <node id="J10_3" x="35.00" y="45.00" type="priority" />
  <node id="J10_4" x="45.00" y="45.00" type="priority" />
  <node id="J10_10" x="105.00" y="45.00" type="priority" />
  <node id="J10_11" x="115.00" y="45.00" type="priority" />
  <node id="J11_3" x="35.00" y="35.00" type="priority" />
  <node id="J11_4" x="45.00" y="35.00" type="priority" />
  <node id="J11_10" x="105.00" y="35.00" type="priority" />
  <node id="J11_11" x="115.00" y="35.00" type="priority" />
  <node id="E4_in" x="0.00" y="105.00" />
  <node id="E4_out" x="150.00" y="105.00" />
  <node id="W3_in" x="150.00" y="115.00" />
  <node id="W3_out" x="0.00" y="115.00" />
  <node id="E11_in" x="0.00" y="35.00" />
  <node id="E11_out" x="150.00" y="35.00" />
  <node id="W10_in" x="150.00" y="45.00" />
  <node id="W10_out" x="0.00" y="45.00" />
  <node id="S3_in" x="35.00" y="150.00" />
  <node id="S3_out" x="35.00" y="0.00" />
  <node id="N4_in" x="45.00" y="0.00" />
  <node id="N4_out" x="45.00" y="150.00" />
  <node id="S10_in" x="105.00" y="150.00" />
  <node id="S10_out" x="105.00" y="0.00" />
  <node id="N11_in" x="115.00" y="0.00" />
  <node id="N11_out" x="115.00" y="150.00" />
</nodes>
