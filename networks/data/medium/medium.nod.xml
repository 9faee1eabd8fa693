<?xml version='1.0' encoding='UTF-8'?>
<nodes>
  <node id="J6_6" x="65.00" y="75.00" type="priority" />
  <node id="J6_7" x="75.00" y="75.00" type="priority" />
  <node id="J7_6" x="65.00" y="65.00" type="priority" />
  <node id="J7_7" x="75.00" y="65.00" type="priority" />
  <node id="E7_in" x="0.00" y="65.00" />
  <node id="E7_out" x="140.00" y="65.00" />
  <node id="W6_in" x="140.00" y="75.00" />
  <node id="W6_out" x="0.00" y="75.00" />
  <node id="S6_in" x="65.00" y="140.00" />
  <node id="S6_out" x="65.00" y="0.00" />
  <node id="N7_in" x="75.00" y="0.00" />
  <node id="N7_out" x="75.00" y="140.00" />
</nodes>
